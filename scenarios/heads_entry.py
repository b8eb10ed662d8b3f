"""The star-tracker heads of a scenario: one ``[star_tracker]`` table, or ``[[star_tracker]]``
as an array of tables, one per head (:func:`parse_heads`), each made into a
:class:`TrackerSettings` (:func:`parse_star_tracker`).

Every head has its camera (a preset or a camera file), frame rate, latency, exclusion angles,
read-out and mode logic, and its mount: ``boresight_b`` and ``up_b``, body-frame vectors
(normalized here; ``up_b`` is made orthogonal to the boresight). The camera frame ``c``
(OpenCV: +Z the boresight, +Y down the image) is then ``z = boresight``, ``y = -up``,
``x = y × z`` (:meth:`~citlalli.startracker.camera.CameraMount.from_boresight`). The first head
may leave both out: it is then the model's camera site (``models/cubesat.xml``); every other
head gives both. The heads share the loop, so they agree on ``images`` (vectors or images).

Errors name the head: ``star_tracker.rate_hz`` for the one table, ``star_tracker[1].up_b`` in
an array.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from citlalli.bounds import (
    bounded,
    check_bounds,
    check_table,
    default_of,
    field_range,
    like,
    toml_types,
)
from citlalli.errors import (
    ConfigError,
    check_choice,
    check_finite_fields,
    check_vector,
)
from citlalli.scenarios.plugins import ExternalSettings, check_plugin_name, parse_external
from citlalli.scenarios.tomlfile import take_table
from citlalli.startracker.camera import CameraMount
from citlalli.startracker.exclusion import ExclusionConfig
from citlalli.startracker.identify.registry import ALGORITHMS
from citlalli.startracker.readout import ReadoutConfig
from citlalli.startracker.sensor import STAR_CAMERA_PRESETS, StarCameraConfig, star_camera_preset
from citlalli.startracker.tracker import TrackerConfig

DEFAULT_CAMERA = "narrow-10deg"
#: Most heads a scenario may carry.
MAX_HEADS = 8
#: Least angle between a head's boresight and its up vector (deg): below it the roll is
#: ill-defined.
MIN_UP_ANGLE_DEG = 1.0


@dataclass(frozen=True)
class TrackerSettings:
    """A star-tracker head (``[star_tracker]``, or one table of ``[[star_tracker]]``): the
    camera, the frame rate, the mount and the tracker's settings (``lost_after`` and
    ``latency_s`` as :class:`~citlalli.startracker.tracker.TrackerConfig` declares them)."""

    camera: StarCameraConfig
    rate_hz: float = bounded(5.0, 0.01, 50.0)
    latency_s: float = like(TrackerConfig, "latency_s")
    images: bool = True
    lost_after: int = like(TrackerConfig, "lost_after")
    #: Refer each solution to the catalogue frame given the observer's velocity, as flight
    #: trackers do (:func:`~citlalli.startracker.aberration.corrected_attitude`); off, the
    #: built-in tracker's attitudes carry the ~20 arcsec of aberration the frames show.
    aberration_correction: bool = like(TrackerConfig, "aberration_correction")
    algorithm: str = "tetra"
    #: Which tracker flies (:mod:`citlalli.scenarios.plugins`): "builtin", "external", a
    #: registered name or "package.module:Class".
    plugin: str = "builtin"
    #: ``[star_tracker.options]``: keyword arguments of a plugin class.
    options: tuple[tuple[str, object], ...] = ()
    #: ``[star_tracker.external]``, for ``plugin = "external"``.
    external: ExternalSettings | None = None
    #: 1-sigma uncertainty of the tracker mount's ground calibration (arcsec, camera axes):
    #: unobservable in flight with one tracker; reported with the true body's error.
    mount_sigma_arcsec: tuple[float, float, float] = bounded((0.0, 0.0, 0.0), 0.0, 3600.0)
    #: The head's mount: its boresight and the image's up direction, body axes (unit vectors,
    #: ``up_b`` orthogonal to ``boresight_b``; a file's are normalized and ``up_b`` made
    #: orthogonal); None: the model's camera site (first head only).
    boresight_b: tuple[float, float, float] | None = None
    up_b: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        check_finite_fields(self, "star_tracker")
        check_bounds(self, "star_tracker")
        if (self.boresight_b is None) != (self.up_b is None):
            raise ConfigError("star_tracker.up_b", self.up_b, "given with boresight_b, or neither")
        if self.boresight_b is not None:
            mount_vectors(self.boresight_b, self.up_b, "star_tracker")


#: ``[star_tracker]``'s keys, in the order errors list them: None, the type of the
#: :class:`TrackerSettings` field of that name; else the key's own type.
STAR_TRACKER_KEYS = {
    "camera": str,
    "rate_hz": None,
    "latency_s": None,
    "images": None,
    "lost_after": None,
    "aberration_correction": None,
    "exclusion_sun_deg": float,
    "exclusion_earth_limb_deg": float,
    "exclusion_moon_deg": float,
    "exposure_s": float,
    "algorithm": None,
    "plugin": None,
    "options": dict,
    "external": dict,
    "mount_sigma_arcsec": None,
    "readout": dict,
    "boresight_b": list,
    "up_b": list,
}
#: ``[star_tracker]`` keys of :class:`~citlalli.startracker.exclusion.ExclusionConfig` fields.
EXCLUSION_KEYS = {
    "exclusion_sun_deg": "sun_deg",
    "exclusion_earth_limb_deg": "earth_limb_deg",
    "exclusion_moon_deg": "moon_deg",
}


def parse_heads(value, source: str) -> tuple[TrackerSettings, ...]:
    """``[star_tracker]`` (one head) or ``[[star_tracker]]`` (1 to :data:`MAX_HEADS` heads):
    each head's settings, the first first."""
    if isinstance(value, dict):
        return (parse_star_tracker(value, source),)
    if not isinstance(value, list) or not value or len(value) > MAX_HEADS:
        raise ConfigError(
            "star_tracker", value, f"a table [star_tracker] or 1 to {MAX_HEADS} [[star_tracker]]"
        )
    heads = tuple(
        parse_star_tracker(st, source, f"star_tracker[{k}]", first=k == 0)
        for k, st in enumerate(value)
    )
    for k, h in enumerate(heads[1:], 1):
        if h.images != heads[0].images:
            raise ConfigError(
                f"star_tracker[{k}].images", h.images, f"{heads[0].images} (as star_tracker[0]: "
                "every head flies in the same loop, with images or vectors)",
            )  # fmt: skip
    return heads


def parse_star_tracker(
    st: dict, source: str, where: str = "star_tracker", first: bool = True
) -> TrackerSettings:
    """One head (``where``: its table's name in errors): the camera and its read-out, the
    plugin, the tracker's settings and the mount (required unless ``first``)."""
    st = dict(st)
    types_ = toml_types(TrackerSettings)
    take_table(st, {k: t or types_[k] for k, t in STAR_TRACKER_KEYS.items()}, where)
    check_table(st, TrackerSettings, where)
    plugin = _tracker_plugin(st, where)
    external = parse_external(st["external"]) if "external" in st else None
    cam = _tracker_camera(st, plugin, source, where)
    rate_hz = float(st.get("rate_hz", default_of(TrackerSettings, "rate_hz")))
    if cam.optics.exposure_s > 1.0 / rate_hz:
        raise ConfigError(
            f"{where}.exposure_s", cam.optics.exposure_s, f"<= 1 / rate_hz = {1 / rate_hz:g} s"
        )
    algorithm = st.get("algorithm", default_of(TrackerSettings, "algorithm"))
    settings = {k: st[k] for k in ("images", "lost_after", "aberration_correction") if k in st}
    if "latency_s" in st:
        settings["latency_s"] = float(st["latency_s"])
    return TrackerSettings(
        cam,
        rate_hz,
        **settings,
        algorithm=check_choice(f"{where}.algorithm", algorithm, ALGORITHMS),
        plugin=plugin,
        options=tuple(st.get("options", {}).items()),
        external=external,
        mount_sigma_arcsec=check_vector(
            f"{where}.mount_sigma_arcsec",
            st.get("mount_sigma_arcsec", default_of(TrackerSettings, "mount_sigma_arcsec")),
            3,
        ),
        **_mount(st, where, first),
    )


def _mount(st: dict, where: str, first: bool) -> dict:
    """``boresight_b`` and ``up_b`` of a head: unit vectors, up orthogonal to the boresight."""
    given = [k for k in ("boresight_b", "up_b") if k in st]
    if not given and first:
        return {}
    if len(given) < 2:
        missing = "up_b" if "boresight_b" in given else "boresight_b"
        why = "with boresight_b and up_b both" if first else "on every head after the first"
        raise ConfigError(
            f"{where}.{missing}", None, f"a body-frame vector [x, y, z] ({why})"
        )  # fmt: skip
    z, up = mount_vectors(st["boresight_b"], st["up_b"], where)
    return {"boresight_b": z, "up_b": up}


def mount_vectors(boresight_b, up_b, where: str) -> tuple[tuple, tuple]:
    """A head's ``boresight_b`` and ``up_b`` as unit vectors, up made orthogonal to the
    boresight; refused (naming ``where.boresight_b`` or ``where.up_b``) if not 3 finite
    numbers, zero, or up within :data:`MIN_UP_ANGLE_DEG` of the boresight."""
    z = np.array(check_vector(f"{where}.boresight_b", boresight_b, 3))
    up = np.array(check_vector(f"{where}.up_b", up_b, 3))
    for key, v, given in (("boresight_b", z, boresight_b), ("up_b", up, up_b)):
        if np.linalg.norm(v) < 1e-6:
            raise ConfigError(f"{where}.{key}", list(given), "a non-zero vector")
    z = z / np.linalg.norm(z)
    up = up / np.linalg.norm(up)
    if float(np.linalg.norm(np.cross(z, up))) < math.sin(math.radians(MIN_UP_ANGLE_DEG)):
        raise ConfigError(
            f"{where}.up_b", list(up_b),
            f"a vector at least {MIN_UP_ANGLE_DEG:g} deg from boresight_b",
        )  # fmt: skip
    up = up - z * float(z @ up)
    up = up / np.linalg.norm(up)
    return tuple(float(x) for x in z), tuple(float(x) for x in up)


def _tracker_plugin(st: dict, where: str) -> str:
    """``[star_tracker] plugin`` and the keys that go (or do not go) with it."""
    plugin = check_plugin_name(st.get("plugin", "builtin"), f"{where}.plugin")
    if plugin != "builtin" and not st.get("images", True):
        raise ConfigError(f"{where}.images", False, f"true: the plugin {plugin!r} reads images")
    if "external" in st and plugin != "external":
        raise ConfigError(f"{where}.external", st["external"], 'only with plugin = "external"')
    if "options" in st and plugin in ("builtin", "external"):
        raise ConfigError(f"{where}.options", st["options"], "only with a plugin class")
    if plugin == "external" and "external" not in st:
        raise ConfigError(f"{where}.external", None, "a table with the tracker's command")
    return plugin


def _tracker_camera(st: dict, plugin: str, source: str, where: str) -> StarCameraConfig:
    """The camera of a head with the table's exclusion angles, exposure and read-out."""
    for key, name in EXCLUSION_KEYS.items():
        if key in st:
            field_range(ExclusionConfig, name, scenario=True).check(f"{where}.{key}", st[key])
    cam = _camera(st.get("camera", DEFAULT_CAMERA), source, where)
    # The camera's angles unless the table gives them; the baffle's fall-off the default's.
    excl = {n: st.get(k, getattr(cam.exclusion, n)) for k, n in EXCLUSION_KEYS.items()}
    cam = replace(cam, exclusion=ExclusionConfig(**excl))
    if "readout" in st:
        ro = dict(st["readout"])
        take_table(ro, toml_types(ReadoutConfig), f"{where}.readout")
        check_table(ro, ReadoutConfig, f"{where}.readout")
        cam = replace(cam, readout=ReadoutConfig(**{**vars(cam.readout), **ro}))
        if cam.readout.windowed and plugin == "external":
            raise ConfigError(
                f"{where}.readout.mode",
                "windowed",
                '"full" for an external tracker (the wire protocol carries full frames)',
            )
    if "exposure_s" in st:
        cam = replace(cam, optics=replace(cam.optics, exposure_s=st["exposure_s"]))
    return cam


def _camera(name: str, source: str, where: str) -> StarCameraConfig:
    """A head's ``camera``: a preset's name, or a camera file (a value ending in ``.toml``; a
    relative path is taken from the scenario file's folder)."""
    if not name.lower().endswith(".toml"):
        return star_camera_preset(check_choice(f"{where}.camera", name, STAR_CAMERA_PRESETS))
    from citlalli.startracker.camera_file import load_camera

    path = Path(name).expanduser()
    if not path.is_absolute() and not source.startswith("<"):
        path = Path(source).parent / path
    try:
        return load_camera(path)
    except ConfigError as exc:  # the camera file's error, inside the scenario's
        where_file = f"{exc.source}: " if exc.source and exc.field != "camera" else ""
        raise ConfigError(
            f"{where}.camera ({where_file}{exc.field})", exc.value, exc.allowed
        ) from None


def head_mount(st: TrackerSettings, model) -> CameraMount:
    """A head's nominal mount: its ``boresight_b`` and ``up_b``, or the camera site of
    ``model`` (a :class:`~citlalli.sim.model.CubeSatModel`) for a head without them."""
    if st.boresight_b is None:
        return CameraMount(model.star_tracker.R_bs)
    return CameraMount.from_boresight(st.boresight_b, st.up_b)
