"""A sky photo as the fit reads it: its pixels in the camera's own ADC counts, and its file.

A camera writes its ADC's counts into a file of its own bit depth: a 12-bit ADC into a 16-bit
TIFF is left-shifted by 4 (every value a multiple of 16, the saturated ones 65535), an 8-bit
JPEG is quantized in the DCT domain at some quality. The fit works in ADC counts (DN), so that
the noise it measures includes the ADC's own quantization (1/12 DN^2) and a render written back
through :func:`citlalli.startracker.imagefile.write_frame_image` holds the same values.

* ``lsb_shift``: the number of low bits that are 0 in every unsaturated pixel (at most 8).
* JPEG quality: the IJG scaling of the standard luminance table (ITU-T T.81 Annex K):
  ``Q = (T_K * S + 50) // 100`` with ``S = 5000 / q`` for ``q < 50`` and ``200 - 2 q`` above;
  ``q`` is read back from the file's first quantization table (Pillow).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from citlalli.errors import ConfigError
from citlalli.startracker.imagecheck import channel_mean, image_problem

#: The standard JPEG luminance quantization table (ITU-T T.81, Table K.1), zig-zag order.
_JPEG_LUMA_K1_ZIGZAG = np.array(
    [16, 11, 12, 14, 12, 10, 16, 14, 13, 14, 18, 17, 16, 19, 24, 40, 26, 24, 22, 22, 24, 49,
     35, 37, 29, 40, 58, 51, 61, 60, 57, 51, 56, 55, 64, 72, 92, 78, 64, 68, 87, 69, 55, 56,
     80, 109, 81, 87, 95, 98, 103, 104, 103, 62, 77, 113, 121, 112, 100, 120, 92, 101, 103,
     99],
    dtype=float,
)  # fmt: skip


@dataclass(frozen=True)
class Photo:
    """One photo of the camera being fitted.

    Attributes
    ----------
    name
        Where it came from (a file name), for messages and the report.
    dn
        (H, W) float32 pixels in ADC counts (the file's values ``>> lsb_shift``; colour
        averaged to grey).
    bit_depth
        8 or 16: the file's sample depth.
    lsb_shift
        Low bits that are 0 in every unsaturated pixel of the file.
    colour
        ``"mono"`` or ``"rgb"``.
    jpeg_quality
        The IJG quality of a JPEG file (1-100), else ``None``.
    saturation_dn
        The largest ADC count the file can hold, ``(2**bit_depth - 1) >> lsb_shift``.
    exposure_s
        The exposure, if known.
    epoch_utc
        When it was taken (ISO 8601), if known.
    altitude_deg
        The boresight's altitude above the horizon of a photo taken from the ground (deg), if
        known (:mod:`.atmosphere`).
    """

    name: str
    dn: np.ndarray
    bit_depth: int
    lsb_shift: int
    colour: str
    jpeg_quality: int | None
    saturation_dn: float
    exposure_s: float | None = None
    epoch_utc: str | None = None
    altitude_deg: float | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.dn.shape

    @property
    def adc_bits(self) -> int:
        return self.bit_depth - self.lsb_shift


def photo_from_array(
    image: np.ndarray,
    name: str = "image",
    jpeg_quality: int | None = None,
    exposure_s: float | None = None,
    epoch_utc: str | None = None,
    altitude_deg: float | None = None,
) -> Photo:
    """A :class:`Photo` of an image as a file holds it (uint8 or uint16, mono or colour)."""
    a = np.asarray(image)
    problem = image_problem(a)
    if problem:
        raise ConfigError("photo", name, problem)
    if a.dtype not in (np.uint8, np.uint16):
        raise ConfigError("photo", f"{name} ({a.dtype})", "8- or 16-bit integer pixels")
    bit_depth = 8 * a.dtype.itemsize
    colour = "rgb" if a.ndim == 3 and a.shape[2] >= 3 else "mono"
    grey = a if a.ndim == 2 else a[:, :, 0]
    top = (1 << bit_depth) - 1
    unsat = grey[grey < top]
    shift = 0
    if unsat.size:
        bits = np.bitwise_or.reduce(unsat.ravel().astype(np.uint32))
        while shift < 8 and not (int(bits) >> shift) & 1:
            shift += 1
    g = channel_mean(a) if colour == "rgb" else grey.astype(np.float32)
    if colour == "rgb" and a.shape[2] == 4:
        g = channel_mean(a[:, :, :3])
    dn = (g / np.float32(1 << shift)).astype(np.float32)
    return Photo(
        name=name,
        dn=dn,
        bit_depth=bit_depth,
        lsb_shift=shift,
        colour=colour,
        jpeg_quality=jpeg_quality,
        saturation_dn=float(top >> shift),
        exposure_s=exposure_s,
        epoch_utc=epoch_utc,
        altitude_deg=altitude_deg,
    )


def jpeg_quality(path: str | Path) -> int | None:
    """The IJG quality (1-100) of a JPEG file from its luminance quantization table, or
    ``None`` for another format."""
    from PIL import Image

    with Image.open(path) as im:
        if im.format != "JPEG":
            return None
        tables = getattr(im, "quantization", None) or {}
    if 0 not in tables:
        return None
    q = np.asarray(tables[0], dtype=float)
    # Invert the scaling for each entry: S = 100 Q / T_K (to within the rounding), then q.
    s = float(np.median(100.0 * q / _JPEG_LUMA_K1_ZIGZAG))
    quality = 5000.0 / s if s >= 100.0 else (200.0 - s) / 2.0
    return int(min(100, max(1, round(quality))))


def epoch_from_name(name: str) -> str | None:
    """An ISO date-time at the start of a file name (``2019-07-29T204726_...``), as UTC."""
    import re

    m = re.match(r"(\d{4})-(\d{2})-(\d{2})T(\d{2}):?(\d{2}):?(\d{2})", Path(name).name)
    if not m:
        return None
    y, mo, d, h, mi, s = m.groups()
    return f"{y}-{mo}-{d}T{h}:{mi}:{s}Z"
