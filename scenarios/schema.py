"""Scenarios as data: the TOML format, its validation, and the typed objects it loads into.

Every table and key is checked: an unknown key, a wrong type or a value out of range raises a
:class:`~citlalli.errors.ConfigError` that names the file, the dotted field and what is allowed.

Layout (all optional but ``name``; units in the key names)::

    name = "lis-to-tracking"
    description = "..."
    duration_s = 600.0
    seed = 1
    epoch_utc = "2026-03-20T00:00:00Z"

    [orbit]          # altitude_km | semi_major_axis_km, eccentricity, inclination_deg,
                     # raan_deg, arg_perigee_deg, mean_anomaly_deg; or tle = [line1, line2]
    [spacecraft]     # wheel_layout = "pyramid4" | "orthogonal3", wheel_preset,
                     # timestep_s, com_offset_m, mass_kg
    [initial]        # boresight ra_deg, dec_deg, roll_deg (or q_ib = [w, x, y, z]),
                     # rate_deg_s = [x, y, z] (body)
    [gyro]           # preset = "stim210" | "bmi088", and any GyroConfig field
    [star_tracker]   # camera (a preset, or a camera file "x.toml", relative to this file:
                     # citlalli.startracker.camera_file), rate_hz, latency_s, images, lost_after,
                     # exposure_s, exclusion_sun_deg, exclusion_earth_limb_deg, exclusion_moon_deg,
                     # algorithm, plugin ("builtin" | "external" | "pkg.mod:Class" | a name),
                     # mount_sigma_arcsec = [x, y, z] (the mount's calibration, camera axes)
    [star_tracker.readout]   # mode = "full" | "windowed", max_windows, max_window_px,
                             # full_frame_every_s (windowed read-out in tracking)
    [star_tracker.options]   # keyword arguments of a plugin class
    [star_tracker.external]  # command = [...], timeout_s, startup_timeout_s, max_timeouts,
                             # latency = "fixed" | "measured"
    [estimator]      # plugin ("builtin" | "pkg.mod:Class" | a name), [estimator.options],
                     # calibration = "off" | "consider" | "estimate" (gyro scale factors and
                     # misalignments), gyro_scale_sigma_ppm, gyro_misalignment_sigma_mrad
    [controller]     # natural_frequency_rad_s, damping_ratio, max_rate_deg_s,
                     # max_accel_deg_s2, detumble_gain, null_space_gain, rate_hz,
                     # plugin, [controller.options]
    [logging]        # rate_hz, image_every

    [[timeline]]     # t_s, mode = "detumble" | "hold" | "slew" | "rate"; targets: ra_deg,
                     # dec_deg, roll_deg; a rate: rate_deg_s = [x, y, z] (body axes)
    [[sensors]]      # plugin = "magnetometer" | "pkg.mod:Class" | a name, rate_hz,
                     # [sensors.options]
    [[faults]]       # t_s, duration_s, kind = "tracker_blinded" | "gyro_spike" | "wheel_failure",
                     # wheel (index), failure = "stuck" | "off", magnitude_deg_s
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from citlalli.errors import (
    ConfigError,
    check_choice,
    check_finite_fields,
    check_range,
    check_vector,
)
from citlalli.estimators.mekf import CALIBRATIONS
from citlalli.scenarios.controller import ControllerConfig
from citlalli.scenarios.dispersions import parse_dispersions
from citlalli.scenarios.plugins import (
    ExternalSettings,
    PluginChoice,
    SensorChoice,
    check_plugin_name,
    parse_choice,
    parse_external,
    parse_sensors,
)
from citlalli.sim.imu import GYRO_PRESETS, GyroConfig, gyro_preset
from citlalli.sim.model import CubeSatConfig
from citlalli.sim.orbit import KeplerElements
from citlalli.sim.wheels import WHEEL_PRESETS, wheel_preset
from citlalli.sim.world import TLE
from citlalli.startracker.exclusion import ExclusionConfig
from citlalli.startracker.identify.registry import ALGORITHMS
from citlalli.startracker.readout import READOUT_MODES, ReadoutConfig
from citlalli.startracker.sensor import STAR_CAMERA_PRESETS, StarCameraConfig, star_camera_preset
from citlalli.timeutil import parse_epoch

MODES = ("detumble", "hold", "slew", "rate")
FAULTS = ("tracker_blinded", "gyro_spike", "wheel_failure")
#: Default physics step of a scenario (s): the controller's period, as in Basilisk's
#: reaction-wheel feedback example. RK4 with the wheels' held Coulomb torque gives the attitude
#: of a 1 ms step to 0.1 arcsec a minute (tests/test_dynamics.py).
SCENARIO_TIMESTEP_S = 0.1


@dataclass(frozen=True)
class Pointing:
    """A boresight direction and roll (deg), or an explicit body attitude."""

    ra_deg: float | None = None
    dec_deg: float | None = None
    roll_deg: float = 0.0
    q_ib: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        check_finite_fields(self, "initial")


@dataclass(frozen=True)
class TimelineEntry:
    t_s: float
    mode: str
    target: Pointing | None = None
    #: A "rate" entry's commanded body rate (deg/s, body axes; scenarios/rate_mode.py).
    rate_deg_s: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        check_finite_fields(self, "timeline")


@dataclass(frozen=True)
class Fault:
    t_s: float
    kind: str
    duration_s: float = 0.0
    wheel: int = 0
    failure: str = "stuck"
    magnitude_deg_s: float = 1.0

    def __post_init__(self) -> None:
        check_finite_fields(self, "faults")


@dataclass(frozen=True)
class TrackerSettings:
    camera: StarCameraConfig
    rate_hz: float = 5.0
    latency_s: float = 0.05
    images: bool = True
    lost_after: int = 3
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
    mount_sigma_arcsec: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        check_finite_fields(self, "star_tracker")


@dataclass(frozen=True)
class EstimatorSettings:
    """``[estimator]`` settings of the built-in MEKF (also given to a plugin as its default):
    what it does with the gyro's scale factors and misalignments, and their prior sigmas."""

    calibration: str = "off"
    #: Prior sigmas; None: the gyro's datasheet values (``[gyro]`` scale_factor_ppm and
    #: misalignment_mrad).
    gyro_scale_sigma_ppm: float | None = None
    gyro_misalignment_sigma_mrad: float | None = None

    def __post_init__(self) -> None:
        check_finite_fields(self, "estimator")
        check_choice("estimator.calibration", self.calibration, CALIBRATIONS)
        if self.gyro_scale_sigma_ppm is not None:
            check_range("estimator.gyro_scale_sigma_ppm", self.gyro_scale_sigma_ppm, 0.0, 1e5)
        if self.gyro_misalignment_sigma_mrad is not None:
            check_range(
                "estimator.gyro_misalignment_sigma_mrad",
                self.gyro_misalignment_sigma_mrad, 0.0, 100.0,
            )  # fmt: skip


@dataclass(frozen=True)
class LoggingSettings:
    rate_hz: float = 2.0
    image_every: int = 5

    def __post_init__(self) -> None:
        check_finite_fields(self, "logging")
        check_range("logging.rate_hz", self.rate_hz, 0.01, 100.0)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    seed: int
    epoch_utc: str
    orbit: KeplerElements | TLE
    spacecraft: CubeSatConfig
    initial: Pointing
    initial_rate_deg_s: tuple[float, float, float]
    gyro: GyroConfig
    star_tracker: TrackerSettings
    controller: ControllerConfig
    logging: LoggingSettings
    timeline: tuple[TimelineEntry, ...]
    faults: tuple[Fault, ...]
    source: str = ""
    dispersions: tuple = ()
    #: ``[estimator]``: the built-in MEKF or a plugin.
    estimator: PluginChoice = PluginChoice()
    #: ``plugin`` / ``options`` of ``[controller]``: the built-in timeline controller or a
    #: plugin.
    controller_plugin: PluginChoice = PluginChoice()
    #: ``[[sensors]]``: extra sensors feeding the estimator.
    sensors: tuple[SensorChoice, ...] = ()
    #: ``[estimator]`` settings of the built-in filter (gyro calibration states).
    estimator_settings: EstimatorSettings = EstimatorSettings()

    def __post_init__(self) -> None:
        check_finite_fields(self, "")
        check_duration("duration_s", self.duration_s, self)


def loop_tick_s(sc: Scenario) -> float:
    """The loop's tick (s): whole physics steps at the fastest of the tracker, controller and
    logging rates (:func:`check_step_and_rates`)."""
    dt = sc.spacecraft.timestep_s
    tick_hz = max(sc.controller.rate_hz, sc.star_tracker.rate_hz, sc.logging.rate_hz)
    return max(1, int(round(1.0 / (tick_hz * dt)))) * dt


def check_duration(field: str, duration_s: Any, sc: Scenario) -> float:
    """``duration_s`` if it is a run of at least one loop tick and at most 30 days."""
    d = check_range(field, duration_s, 0.0, 30 * 86400.0, lo_open=True)
    tick = loop_tick_s(sc)
    if round(d / tick) < 1:
        raise ConfigError(field, duration_s, f">= one loop tick ({tick:g} s) and <= 30 days")
    return d


def _take(table: dict, allowed: dict[str, type | tuple], where: str) -> dict:
    """Check a table's keys and types; returns it."""
    if not isinstance(table, dict):
        raise ConfigError(where, table, "a table")
    for key, value in table.items():
        if key not in allowed:
            raise ConfigError(
                f"{where}.{key}" if where else key, value, "one of the keys " + ", ".join(allowed)
            )
        want = allowed[key]
        if want is dict and not isinstance(value, dict):
            name = f"{where}.{key}" if where else key
            if isinstance(value, list):  # [[name]]: say so, without echoing its tables
                raise ConfigError(name, f"[[{name}]]", f"a table [{name}], not an array of tables")
            raise ConfigError(name, value, f"a table [{name}]")
        if want is float and isinstance(value, int) and not isinstance(value, bool):
            continue
        if want is float and not isinstance(value, float):
            raise ConfigError(f"{where}.{key}" if where else key, value, "a number")
        if (
            want in (int, str, bool, list)
            and not isinstance(value, want)
            or (want is int and isinstance(value, bool))
        ):
            raise ConfigError(f"{where}.{key}" if where else key, value, f"a {want.__name__}")
    return table


def _bounded(table: dict, where: str, bounds: dict) -> None:
    """Check the keys of ``table`` that ``bounds`` names: ``key: (lo, hi)`` (closed; ``lo``
    None for > 0), so that a huge or negative value is refused here, naming the field."""
    for key, (lo, hi) in bounds.items():
        if key in table:
            check_range(f"{where}.{key}", table[key], 0.0 if lo is None else lo, hi,
                        lo_open=lo is None)  # fmt: skip


def _pointing(t: dict, where: str) -> Pointing:
    _take(
        t,
        {
            "ra_deg": float,
            "dec_deg": float,
            "roll_deg": float,
            "q_ib": list,
            "t_s": float,
            "mode": str,
            "rate_deg_s": list,
        },
        where,
    )
    if "q_ib" in t:
        q = check_vector(f"{where}.q_ib", t["q_ib"], 4)
        if math.hypot(*q) == 0:
            raise ConfigError(f"{where}.q_ib", t["q_ib"], "a non-zero quaternion [w, x, y, z]")
        return Pointing(q_ib=q)
    if "ra_deg" not in t or "dec_deg" not in t:
        raise ConfigError(f"{where}.ra_deg/dec_deg", None, "both ra_deg and dec_deg (or q_ib)")
    return Pointing(
        check_range(f"{where}.ra_deg", t["ra_deg"], -360.0, 360.0),
        check_range(f"{where}.dec_deg", t["dec_deg"], -90.0, 90.0),
        check_range(f"{where}.roll_deg", t.get("roll_deg", 0.0), -360.0, 360.0),
    )


def _camera(name: str, source: str) -> StarCameraConfig:
    """``[star_tracker] camera``: a preset's name, or a camera file (a value ending in
    ``.toml``; a relative path is taken from the scenario file's folder)."""
    if not name.lower().endswith(".toml"):
        return star_camera_preset(check_choice("star_tracker.camera", name, STAR_CAMERA_PRESETS))
    from citlalli.startracker.camera_file import load_camera

    path = Path(name).expanduser()
    if not path.is_absolute() and not source.startswith("<"):
        path = Path(source).parent / path
    try:
        return load_camera(path)
    except ConfigError as exc:  # the camera file's error, inside the scenario's
        where = f"{exc.source}: " if exc.source and exc.field != "camera" else ""
        raise ConfigError(
            f"star_tracker.camera ({where}{exc.field})", exc.value, exc.allowed
        ) from None


def parse_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    """Validate a scenario dictionary (as read from TOML)."""
    try:
        return _parse(data, source)
    except ConfigError as exc:
        raise exc.with_source(source) from None


def _parse(d: dict, source: str) -> Scenario:
    _take(
        d,
        {
            "name": str,
            "description": str,
            "duration_s": float,
            "seed": int,
            "epoch_utc": str,
            "orbit": dict,
            "spacecraft": dict,
            "initial": dict,
            "gyro": dict,
            "star_tracker": dict,
            "estimator": dict,
            "sensors": list,
            "controller": dict,
            "logging": dict,
            "timeline": list,
            "faults": list,
            "dispersions": dict,
        },
        "",
    )
    if "name" not in d:
        raise ConfigError("name", None, "a scenario name")
    duration = check_range(
        "duration_s", d.get("duration_s", 600.0), 0.0, 30 * 86400.0, lo_open=True
    )
    seed = d.get("seed", 1)
    if seed < 0:
        raise ConfigError("seed", seed, "an integer >= 0")
    epoch = d.get("epoch_utc", "2026-03-20T00:00:00Z")
    parse_epoch(epoch, "epoch_utc")

    o = d.get("orbit", {})
    keys = {f.name: float for f in fields(KeplerElements)}
    keys.update(j2=bool, tle=list)
    _take(o, keys, "orbit")
    # Angles within a turn either way; sizes within the Moon's distance (a float overflows).
    _bounded(o, "orbit", {"raan_deg": (-360.0, 360.0), "arg_perigee_deg": (-360.0, 360.0),
                          "mean_anomaly_deg": (-360.0, 360.0), "altitude_km": (100.0, 4e5),
                          "semi_major_axis_km": (None, 4e5)})  # fmt: skip
    if "tle" in o:
        if len(o["tle"]) != 2 or not all(isinstance(x, str) for x in o["tle"]):
            raise ConfigError("orbit.tle", o["tle"], "two strings (the TLE lines)")
        orbit: KeplerElements | TLE = TLE(*o["tle"])
    else:
        orbit = KeplerElements(**o)

    s = d.get("spacecraft", {})
    _take(
        s,
        {
            "wheel_layout": str,
            "wheel_preset": str,
            "timestep_s": float,
            "com_offset_m": list,
            "mass_kg": float,
        },
        "spacecraft",
    )
    wheel = wheel_preset(
        check_choice("spacecraft.wheel_preset", s.get("wheel_preset", "rw0.01"), WHEEL_PRESETS)
    )
    sc = CubeSatConfig(
        wheel_layout=s.get("wheel_layout", "pyramid4"),
        wheel=wheel,
        timestep_s=s.get("timestep_s", SCENARIO_TIMESTEP_S),
        com_offset_m=tuple(check_vector("spacecraft.com_offset_m", s["com_offset_m"], 3))
        if "com_offset_m" in s
        else None,
        mass_kg=s.get("mass_kg"),
    )
    for k, x in enumerate(sc.com_offset_m or ()):  # inside the bus
        half = sc.bus_size_m[k] / 2
        check_range(f"spacecraft.com_offset_m[{k}]", x, -half, half)

    ini = d.get("initial", {"ra_deg": 0.0, "dec_deg": 0.0})
    initial = _pointing(ini, "initial")
    rate = check_vector("initial.rate_deg_s", ini.get("rate_deg_s", [0.0, 0.0, 0.0]), 3)
    for k, r in enumerate(rate):
        check_range(f"initial.rate_deg_s[{k}]", r, -30.0, 30.0)

    gy = dict(d.get("gyro", {}))
    preset = gy.pop("preset", "stim210")
    _take(gy, {f.name: float for f in fields(GyroConfig)}, "gyro")
    # Datasheet units; the bounds are wide of any MEMS or FOG gyro (ARW > 0: the filter's noise).
    _bounded(gy, "gyro", {
        "arw_deg_per_rt_h": (None, 100.0), "bias_instability_deg_per_h": (0.0, 1000.0),
        "bias_correlation_time_s": (None, 1e6), "rrw_deg_per_h_per_rt_h": (0.0, 1000.0),
        "turn_on_bias_deg_per_h": (0.0, 36000.0), "scale_factor_ppm": (0.0, 1e5),
        "misalignment_mrad": (0.0, 100.0), "resolution_deg_per_s": (0.0, 1.0),
        "range_deg_per_s": (None, 1e4),
    })  # fmt: skip
    check_choice("gyro.preset", preset, GYRO_PRESETS)
    gyro = gyro_preset(preset, **gy)

    st = dict(d.get("star_tracker", {}))
    _take(
        st,
        {
            "camera": str,
            "rate_hz": float,
            "latency_s": float,
            "images": bool,
            "lost_after": int,
            "exclusion_sun_deg": float,
            "exclusion_earth_limb_deg": float,
            "exclusion_moon_deg": float,
            "exposure_s": float,
            "algorithm": str,
            "plugin": str,
            "options": dict,
            "external": dict,
            "mount_sigma_arcsec": list,
            "readout": dict,
        },
        "star_tracker",
    )
    # The Earth's limb kept at least at the boresight's edge (a negative angle let it in).
    _bounded(st, "star_tracker", {"exclusion_earth_limb_deg": (0.0, 180.0)})
    plugin = check_plugin_name(st.get("plugin", "builtin"), "star_tracker.plugin")
    if plugin != "builtin" and not st.get("images", True):
        raise ConfigError("star_tracker.images", False, f"true: the plugin {plugin!r} reads images")
    if "external" in st and plugin != "external":
        raise ConfigError("star_tracker.external", st["external"], 'only with plugin = "external"')
    if "options" in st and plugin in ("builtin", "external"):
        raise ConfigError("star_tracker.options", st["options"], "only with a plugin class")
    if plugin == "external" and "external" not in st:
        raise ConfigError("star_tracker.external", None, "a table with the tracker's command")
    external = parse_external(st["external"]) if "external" in st else None
    cam = _camera(st.get("camera", "narrow-10deg"), source)
    excl = ExclusionConfig(
        sun_deg=st.get("exclusion_sun_deg", cam.exclusion.sun_deg),
        earth_limb_deg=st.get("exclusion_earth_limb_deg", cam.exclusion.earth_limb_deg),
        moon_deg=st.get("exclusion_moon_deg", cam.exclusion.moon_deg),
    )
    cam = replace(cam, exclusion=excl)
    if "readout" in st:
        ro = dict(st["readout"])
        _take(
            ro,
            {"mode": str, "max_windows": int, "max_window_px": int, "full_frame_every_s": float},
            "star_tracker.readout",
        )
        _bounded(ro, "star_tracker.readout", {"full_frame_every_s": (None, 86400.0)})
        cam = replace(cam, readout=ReadoutConfig(**{**vars(cam.readout), **ro}))
        if cam.readout.windowed and plugin == "external":
            raise ConfigError(
                "star_tracker.readout.mode",
                "windowed",
                '"full" for an external tracker (the wire protocol carries full frames)',
            )
    if "exposure_s" in st:
        cam = replace(cam, optics=replace(cam.optics, exposure_s=st["exposure_s"]))
    rate_hz = check_range("star_tracker.rate_hz", st.get("rate_hz", 5.0), 0.01, 50.0)
    if cam.optics.exposure_s > 1.0 / rate_hz:
        raise ConfigError(
            "star_tracker.exposure_s", cam.optics.exposure_s, f"<= 1 / rate_hz = {1 / rate_hz:g} s"
        )
    tracker = TrackerSettings(
        cam,
        rate_hz,
        check_range("star_tracker.latency_s", st.get("latency_s", 0.05), 0.0, 1.0 / rate_hz),
        st.get("images", True),
        int(check_range("star_tracker.lost_after", st.get("lost_after", 3), 1, 1000)),
        check_choice("star_tracker.algorithm", st.get("algorithm", "tetra"), ALGORITHMS),
        plugin,
        tuple(st.get("options", {}).items()),
        external,
        check_vector("star_tracker.mount_sigma_arcsec", st.get("mount_sigma_arcsec", [0, 0, 0]), 3),
    )
    for k, v in enumerate(tracker.mount_sigma_arcsec):
        check_range(f"star_tracker.mount_sigma_arcsec[{k}]", v, 0.0, 3600.0)

    c = dict(d.get("controller", {}))
    _take(
        c,
        {**{f.name: float for f in fields(ControllerConfig)}, "plugin": str, "options": dict},
        "controller",
    )
    _bounded(c, "controller", {"detumble_gain": (None, 10.0), "null_space_gain": (0.0, 10.0)})
    controller_plugin = parse_choice(c, "controller", "controller")
    c.pop("plugin", None)
    c.pop("options", None)
    controller = ControllerConfig(**c)
    est = dict(d.get("estimator", {}))
    _take(
        est,
        {
            "plugin": str,
            "options": dict,
            "calibration": str,
            "gyro_scale_sigma_ppm": float,
            "gyro_misalignment_sigma_mrad": float,
        },
        "estimator",
    )
    estimator = parse_choice(est, "estimator", "estimator")
    estimator_settings = EstimatorSettings(
        **{k: v for k, v in est.items() if k not in ("plugin", "options")}
    )
    sensors = parse_sensors(d.get("sensors", []))

    lg = d.get("logging", {})
    _take(lg, {"rate_hz": float, "image_every": int}, "logging")
    logging = LoggingSettings(
        check_range("logging.rate_hz", lg.get("rate_hz", 2.0), 0.01, 100.0),
        int(check_range("logging.image_every", lg.get("image_every", 5), 0, 10000)),
    )

    timeline = []
    for k, e in enumerate(d.get("timeline", [{"t_s": 0.0, "mode": "hold"}])):
        where = f"timeline[{k}]"
        _take(
            e,
            {
                "t_s": float,
                "mode": str,
                "ra_deg": float,
                "dec_deg": float,
                "roll_deg": float,
                "q_ib": list,
                "rate_deg_s": list,
            },
            where,
        )
        t_s = check_range(f"{where}.t_s", e.get("t_s", 0.0), 0.0, duration)
        mode = check_choice(f"{where}.mode", e.get("mode", "hold"), MODES)
        target = _pointing(e, where) if ("ra_deg" in e or "q_ib" in e) else None
        if mode == "slew" and target is None:
            raise ConfigError(f"{where}.ra_deg/dec_deg", None, "a target for a slew")
        rate_cmd = check_rate_entry(e, mode, target, where)
        timeline.append(TimelineEntry(t_s, mode, target, rate_cmd))
    timeline.sort(key=lambda e: e.t_s)

    faults = []
    for k, f_ in enumerate(d.get("faults", [])):
        where = f"faults[{k}]"
        _take(
            f_,
            {
                "t_s": float,
                "kind": str,
                "duration_s": float,
                "wheel": int,
                "failure": str,
                "magnitude_deg_s": float,
            },
            where,
        )
        faults.append(
            Fault(
                check_range(f"{where}.t_s", f_.get("t_s", 0.0), 0.0, duration),
                check_choice(f"{where}.kind", f_.get("kind"), FAULTS),
                check_range(f"{where}.duration_s", f_.get("duration_s", 0.0), 0.0, duration),
                int(
                    check_range(
                        f"{where}.wheel",
                        f_.get("wheel", 0),
                        0,
                        3 if sc.wheel_layout == "pyramid4" else 2,
                    )
                ),
                check_choice(f"{where}.failure", f_.get("failure", "stuck"), ("stuck", "off")),
                check_range(
                    f"{where}.magnitude_deg_s", f_.get("magnitude_deg_s", 1.0), -100.0, 100.0
                ),
            )
        )
    check_step_and_rates(
        sc.timestep_s, tracker.rate_hz, controller.rate_hz, logging.rate_hz, source,
        tuple(x.rate_hz for x in sensors),
    )  # fmt: skip
    return Scenario(
        d["name"],
        d.get("description", ""),
        duration,
        seed,
        epoch,
        orbit,
        sc,
        initial,
        rate,
        gyro,
        tracker,
        controller,
        logging,
        tuple(timeline),
        tuple(faults),
        source,
        parse_dispersions(d.get("dispersions", {})),
        estimator,
        controller_plugin,
        sensors,
        estimator_settings,
    )


def check_rate_entry(e: dict, mode: str, target, where: str) -> tuple | None:
    """A timeline entry's ``rate_deg_s``: three body rates (deg/s, each within +-30) for, and
    only for, ``mode = "rate"`` (which takes no target)."""
    rate = e.get("rate_deg_s")
    if mode != "rate":
        if rate is not None:
            raise ConfigError(f"{where}.rate_deg_s", rate, 'only with mode = "rate"')
        return None
    if target is not None:
        raise ConfigError(f"{where}.ra_deg/dec_deg", None, 'no target with mode = "rate"')
    ok = isinstance(rate, list) and len(rate) == 3
    if not ok or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in rate):
        raise ConfigError(f"{where}.rate_deg_s", rate, "[x, y, z] body rates, deg/s")
    return tuple(check_range(f"{where}.rate_deg_s", float(x), -30.0, 30.0) for x in rate)


def check_step_and_rates(
    step_s: float,
    tracker_hz: float,
    controller_hz: float,
    logging_hz: float,
    source=None,
    sensors_hz: tuple[float, ...] = (),
) -> None:
    """The loop ticks at the fastest rate, in whole physics steps; each rate's period must be
    a whole number of ticks (otherwise a rate would silently become another)."""
    fastest = max(tracker_hz, controller_hz, logging_hz)
    steps = round(1.0 / (fastest * step_s))
    if steps < 1 or abs(steps * step_s * fastest - 1.0) > 1e-6:
        raise ConfigError(
            "spacecraft.timestep_s",
            step_s,
            f"a whole fraction of the fastest loop period 1/{fastest:g} Hz",
            source,
        )
    tick = steps * step_s
    for name, hz in (
        ("star_tracker.rate_hz", tracker_hz),
        ("controller.rate_hz", controller_hz),
        ("logging.rate_hz", logging_hz),
        *((f"sensors[{k}].rate_hz", h) for k, h in enumerate(sensors_hz)),
    ):
        n = round(1.0 / (hz * tick))
        if n < 1 or abs(n * tick * hz - 1.0) > 1e-6:
            raise ConfigError(
                name,
                hz,
                f"a rate whose period is a whole number of loop ticks ({tick:g} s)",
                source,
            )


SCENARIO_DIR = Path(__file__).resolve().parent


def builtin_scenarios() -> dict[str, Path]:
    return {p.stem: p for p in sorted(SCENARIO_DIR.glob("*.toml"))}


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a TOML file by path."""
    path = Path(name_or_path)
    if not path.suffix:
        builtin = builtin_scenarios()
        if name_or_path not in builtin:
            raise ConfigError(
                "scenario", name_or_path, "a .toml file or one of " + ", ".join(builtin)
            )
        path = builtin[name_or_path]
    return parse_scenario(read_toml(path, "scenario"), str(path))


#: Largest scenario file read (bytes): a scenario is a page of text, not data.
MAX_TOML_BYTES = 4 << 20


def read_toml(path: Path, field: str = "scenario") -> dict[str, Any]:
    """A TOML file's table; a file that is missing, too large, not UTF-8 text (as TOML must
    be) or not valid TOML is a :class:`ConfigError` naming it and where it goes wrong."""
    if path.is_dir():
        raise ConfigError(field, str(path), "a .toml file (this is a folder)")
    if not path.is_file():
        raise ConfigError(field, str(path), "an existing .toml file")
    try:
        size = path.stat().st_size
        if size > MAX_TOML_BYTES:
            raise ConfigError(
                field, str(path), f"a TOML file of at most {MAX_TOML_BYTES >> 20} MiB "
                f"(this one has {size / 2**20:.1f} MiB)",
            )  # fmt: skip
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(field, str(path), f"a readable file ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark, as Windows editors write, is fine
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ConfigError(
            field, str(path), f"UTF-8 text, as TOML requires (byte 0x{raw[exc.start]:02x} on "
            f"line {line} is not UTF-8: re-save the file as UTF-8)",
        ) from None  # fmt: skip
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(field, str(path), f"valid TOML ({exc})") from None


def with_overrides(
    sc: Scenario,
    duration_s: float | None = None,
    seed: int | None = None,
    images: bool | None = None,
    readout: str | None = None,
) -> Scenario:
    """The scenario with the command line's overrides (``--duration-s``, ``--seed``,
    ``--no-images``, ``--readout``)."""
    if readout is not None:
        check_choice("--readout", readout, READOUT_MODES)
        if readout == "windowed" and sc.star_tracker.plugin == "external":
            raise ConfigError(
                "--readout", readout, '"full" for an external tracker', sc.source or None
            )
        cam = sc.star_tracker.camera
        cam = replace(cam, readout=replace(cam.readout, mode=readout))
        sc = replace(sc, star_tracker=replace(sc.star_tracker, camera=cam))
    if duration_s is not None:
        sc = replace(sc, duration_s=check_duration("--duration-s", duration_s, sc))
    if seed is not None:
        if seed < 0:
            raise ConfigError("--seed", seed, "an integer >= 0")
        sc = replace(sc, seed=seed)
    if images is not None:
        if not images and sc.star_tracker.plugin != "builtin":
            raise ConfigError(
                "--no-images", True, f"runs of the built-in tracker (star_tracker.plugin = "
                f"{sc.star_tracker.plugin!r} reads images)", sc.source or None,
            )  # fmt: skip
        sc = replace(sc, star_tracker=replace(sc.star_tracker, images=images))
    return sc
