"""The image file a star camera writes: bit depth, shifted DN, mono or RGB, JPEG.

A rendered frame is the ADC's DN (:class:`~citlalli.startracker.render.Frame`, ``uint16`` or
``uint8``). A real camera writes them into a file of its own format
(:class:`~citlalli.startracker.sensor.ImageFileConfig`):

* ``bit_depth`` 8 or 16 bits a sample, the DN shifted left by ``lsb_shift`` bits (a 12-bit ADC
  in a 16-bit file: ``value = DN << 4``, so the file spans 0-65520), clipped to the depth;
* ``colour = "rgb"``: the same grey in the three channels (a monochrome sensor behind a
  colour pipeline);
* ``jpeg_quality``: a JPEG of that quality (libjpeg's baseline DCT through OpenCV; 8 bits only),
  whose blocks and quantization are part of what the camera's photos hold.

:func:`encode_frame` gives what reading the written file back gives (OpenCV's
``IMREAD_UNCHANGED``: ``(H, W)`` for mono, ``(H, W, 3)`` for RGB, in the file's dtype), the JPEG
round trip included, so a twin can be measured exactly as the file holds it;
:func:`file_to_dn` takes such pixels back to the DN scale. :func:`write_frame_image` writes the
file (PNG and TIFF lossless; JPEG from the same encoder :func:`encode_frame` decodes), choosing
the container by the path's extension.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from citlalli.cache import write_atomic
from citlalli.errors import ConfigError
from citlalli.startracker.sensor import ImageFileConfig

LOSSLESS_SUFFIXES = (".png", ".tif", ".tiff")
JPEG_SUFFIXES = (".jpg", ".jpeg")
IMAGE_FILE_SUFFIXES = LOSSLESS_SUFFIXES + JPEG_SUFFIXES
#: The quality a JPEG is written with when the camera states none (OpenCV's default).
DEFAULT_JPEG_QUALITY = 95


def file_values(image_dn: np.ndarray, file: ImageFileConfig) -> np.ndarray:
    """The samples of a lossless file of this format: ``DN << lsb_shift`` clipped to the bit
    depth, in ``uint8`` / ``uint16``, mono ``(H, W)`` or RGB ``(H, W, 3)``."""
    a = np.asarray(image_dn)
    if a.ndim != 2:
        raise ConfigError("image", f"shape {a.shape}", "a (H, W) frame of DN")
    dtype = np.uint8 if file.bit_depth == 8 else np.uint16
    x = a.astype(np.int64)
    if file.lsb_shift:
        x = x << file.lsb_shift
    out = np.clip(x, 0, file.max_value).astype(dtype)
    if file.colour == "rgb":
        out = np.repeat(out[:, :, None], 3, axis=2)
    return out


def _jpeg_bytes(values: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", values, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:  # pragma: no cover - OpenCV encodes every 8-bit image
        raise OSError("OpenCV could not encode the JPEG")
    return buf.tobytes()


def encode_frame(image_dn: np.ndarray, file: ImageFileConfig) -> np.ndarray:
    """What reading the camera's file of this frame back gives (module docstring): the
    lossless samples, or for a JPEG camera their JPEG round trip at ``jpeg_quality``."""
    values = file_values(image_dn, file)
    if file.jpeg_quality is None:
        return values
    buf = np.frombuffer(_jpeg_bytes(values, file.jpeg_quality), np.uint8)
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)


def file_to_dn(values: np.ndarray, file: ImageFileConfig) -> np.ndarray:
    """Pixels as a file holds them back on the DN scale (float64, ``(H, W)``): the channels'
    mean, divided by ``2^lsb_shift``."""
    x = np.asarray(values, dtype=np.float64)
    if x.ndim == 3:
        x = x.mean(axis=2)
    return x / float(1 << file.lsb_shift)


def check_image_path(path, file: ImageFileConfig, field: str = "--out") -> Path:
    """``path`` if this camera can write it (by its extension), else a ConfigError naming
    the path and what is allowed."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in IMAGE_FILE_SUFFIXES:
        allowed = "a file name ending in " + ", ".join(IMAGE_FILE_SUFFIXES)
        raise ConfigError(field, str(path), allowed)
    if suffix in JPEG_SUFFIXES and file.bit_depth != 8:
        raise ConfigError(
            field, str(path),
            f"a .png, .tif or .tiff file: this camera writes {file.bit_depth}-bit samples and "
            "a JPEG holds 8",
        )  # fmt: skip
    return path


def write_frame_image(path, image_dn: np.ndarray, file: ImageFileConfig) -> Path:
    """Write the frame as the camera writes it, the container by the extension of ``path``:
    ``.png`` / ``.tif`` / ``.tiff`` (8 or 16 bit; a JPEG camera's pixels after its JPEG round
    trip) or ``.jpg`` / ``.jpeg`` (8-bit cameras only; at ``jpeg_quality``, else 95). The
    file is written beside ``path`` and renamed (an earlier file is replaced whole or not at
    all). Returns ``path``."""
    path = check_image_path(path, file)
    suffix = path.suffix.lower()
    if suffix in JPEG_SUFFIXES:
        data = _jpeg_bytes(file_values(image_dn, file), file.jpeg_quality or DEFAULT_JPEG_QUALITY)

        def write(tmp: Path) -> None:
            tmp.write_bytes(data)
    else:
        values = encode_frame(image_dn, file)

        def write(tmp: Path) -> None:
            if not cv2.imwrite(str(tmp), values):
                raise OSError(f"OpenCV could not write {path}")

    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        write_atomic(path, write, suffix=suffix)
    except OSError as exc:
        raise ConfigError("--out", str(path), f"a writable image path ({exc})") from None
    return path
