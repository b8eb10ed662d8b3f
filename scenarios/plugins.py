"""Which star tracker, estimator and controller fly a scenario: built in, a class of the
user's, a program (trackers), or a plugin an installed package registers.

``[estimator] plugin`` and ``[controller] plugin`` take ``"builtin"`` (the MEKF; the timeline
controller), ``"package.module:Class"`` (with ``[estimator.options]`` / ``[controller.options]``)
or a name registered in the entry-point group ``citlalli.estimators`` / ``citlalli.controllers``;
the class is built as ``Class(context, **options)`` with an
:class:`~citlalli.estimators.interfaces.EstimatorContext` /
:class:`~citlalli.scenarios.interfaces.ControllerContext`. A run whose estimator and controller
are built in runs the compiled loop; any other runs the plain-Python reference loop
(:mod:`citlalli.scenarios.engine.reference`), at Python speed.

``[star_tracker] plugin = ...`` takes:

* ``"builtin"`` (the default): :class:`citlalli.startracker.tracker.StarTracker` (with images)
  or the vector model (``images = false``);
* ``"external"``: a program, spoken to over :mod:`citlalli.startracker.wire`, set up by the
  ``[star_tracker.external]`` table (:class:`ExternalSettings`);
* ``"package.module:Class"``: a class (or factory) called as ``Class(context, **options)`` with
  the :class:`~citlalli.startracker.interfaces.TrackerContext` and the
  ``[star_tracker.options]`` table. A module that is not installed is looked for beside the
  scenario file;
* a name an installed package registers in the entry-point group ``citlalli.star_trackers``
  (``citlalli list --plugins`` lists them; this package registers ``tetra3rs``).

Whatever is built must satisfy :class:`~citlalli.startracker.interfaces.StarTrackerPlugin`;
errors name the scenario file and the field (``docs/plugins.md``).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import sys
from dataclasses import dataclass
from pathlib import Path

from citlalli.errors import ConfigError, PluginError, check_choice, check_finite_fields, check_range
from citlalli.startracker import wire

#: Entry-point groups, by the kind of component.
GROUPS = {
    "star_tracker": "citlalli.star_trackers",
    "estimator": "citlalli.estimators",
    "controller": "citlalli.controllers",
    "sensors": "citlalli.sensors",
}
#: The names that are not entry points, by kind.
BUILTIN = {
    "star_tracker": {
        "builtin": "citlalli.startracker.tracker:StarTracker (vector model with images = false)",
        "external": "a program over citlalli.startracker.wire ([star_tracker.external])",
    },
    "estimator": {"builtin": "citlalli.estimators.mekf:MEKF (attitude + gyro bias)"},
    "controller": {
        "builtin": (
            "citlalli.scenarios.control.controller:TimelineController (the scenario's timeline)"
        )
    },
    "sensors": {"magnetometer": "citlalli.sim.sensors:Magnetometer (three-axis, body-mounted)"},
}
#: The built-in classes a name stands for (beyond "builtin", which each runner builds itself).
BUILTIN_TARGETS = {"sensors": {"magnetometer": "citlalli.sim.sensors:Magnetometer"}}


@dataclass(frozen=True)
class SensorChoice:
    """One ``[[sensors]]`` entry: the sensor, its rate (Hz) and its options."""

    plugin: str
    rate_hz: float
    options: tuple[tuple[str, object], ...] = ()


@dataclass(frozen=True)
class PluginChoice:
    """``plugin`` and ``options`` of an ``[estimator]`` or ``[controller]`` table."""

    plugin: str = "builtin"
    options: tuple[tuple[str, object], ...] = ()

    @property
    def builtin(self) -> bool:
        return self.plugin == "builtin"


@dataclass(frozen=True)
class ExternalSettings:
    """``[star_tracker.external]``: the tracker program and how long to wait for it."""

    command: tuple[str, ...]
    timeout_s: float = 2.0
    startup_timeout_s: float = 30.0
    max_timeouts: int = 5
    latency: str = "fixed"
    transport: str = "unix"
    pixels: str = "socket"
    #: The wire protocol's version (2: a HELLO record first; 3: and the observer's velocity),
    #: where TCP listens, and the
    #: real-time factor (0: off; ``citlalli run --realtime``).
    protocol: int = 1
    bind: str = "127.0.0.1"
    port: int = 0
    realtime: float = 0.0

    def __post_init__(self) -> None:
        check_finite_fields(self, "star_tracker.external")


def parse_external(t: dict, where: str = "star_tracker.external") -> ExternalSettings:
    """Validate an ``[star_tracker.external]`` table."""
    from citlalli.startracker.external import LATENCIES
    from citlalli.startracker.wire import PIXELS, TRANSPORTS

    allowed = {
        "command", "timeout_s", "startup_timeout_s", "max_timeouts", "latency", "transport",
        "pixels", "protocol", "bind", "port", "realtime",
    }  # fmt: skip
    for key in t:
        if key not in allowed:
            raise ConfigError(f"{where}.{key}", t[key], "one of the keys " + ", ".join(allowed))
    cmd = t.get("command")
    if not isinstance(cmd, list) or not cmd or not all(isinstance(a, str) and a for a in cmd):
        raise ConfigError(f"{where}.command", cmd, "a non-empty list of strings (program, args)")
    mt = t.get("max_timeouts", 5)
    if not isinstance(mt, int) or isinstance(mt, bool) or not 1 <= mt <= 1000:
        raise ConfigError(f"{where}.max_timeouts", mt, "an integer from 1 to 1000")
    protocol = t.get("protocol", 1)
    if protocol not in wire.VERSIONS or isinstance(protocol, bool):
        raise ConfigError(
            f"{where}.protocol",
            protocol,
            "1, 2 or 3 (2: a HELLO record first; 3: and the observer's velocity in each frame)",
        )
    port = t.get("port", 0)
    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise ConfigError(f"{where}.port", port, "an integer from 0 (any free port) to 65535")
    bind = t.get("bind", "127.0.0.1")
    if not _is_address(bind):
        raise ConfigError(f"{where}.bind", bind, 'an IP address to listen on, e.g. "127.0.0.1"')
    if (bind != "127.0.0.1" or port) and t.get("transport", "unix") != "tcp":
        raise ConfigError(f"{where}.bind", bind, 'bind and port only with transport = "tcp"')
    return ExternalSettings(
        tuple(cmd),
        check_range(f"{where}.timeout_s", t.get("timeout_s", 2.0), 0.0, 600.0, lo_open=True),
        check_range(
            f"{where}.startup_timeout_s",
            t.get("startup_timeout_s", 30.0),
            0.0,
            600.0,
            lo_open=True,
        ),  # fmt: skip
        mt,
        check_choice(f"{where}.latency", t.get("latency", "fixed"), LATENCIES),
        check_choice(f"{where}.transport", t.get("transport", "unix"), TRANSPORTS),
        check_choice(f"{where}.pixels", t.get("pixels", "socket"), PIXELS),
        protocol,
        bind,
        port,
        check_range(f"{where}.realtime", t.get("realtime", 0.0), 0.0, 1000.0),
    )


def _is_address(s) -> bool:
    import ipaddress

    try:
        return isinstance(s, str) and bool(ipaddress.ip_address(s)) or False
    except ValueError:
        return False


def entry_points(kind: str = "star_tracker") -> dict[str, str]:
    """The plugins installed packages register for ``kind``: name -> ``module:attr``."""
    eps = importlib.metadata.entry_points(group=GROUPS[kind])
    return {ep.name: ep.value for ep in sorted(eps, key=lambda e: e.name)}


def available(kind: str = "star_tracker") -> dict[str, str]:
    """Every name ``plugin`` may take for ``kind`` (besides ``module:Class``)."""
    return {**BUILTIN[kind], **entry_points(kind)}


def check_plugin_name(value, field: str, kind: str = "star_tracker") -> str:
    """A ``plugin`` value's form (what it names is loaded when the run is built)."""
    names = available(kind)
    if isinstance(value, str) and (value in names or _is_target(value)):
        return value
    raise ConfigError(field, value, "one of " + ", ".join(names) + ', or "package.module:Class"')


def _is_target(s: str) -> bool:
    mod, _, attr = s.partition(":")
    return bool(mod) and bool(attr) and all(p.isidentifier() for p in mod.split(".") + [attr])


def resolve(value: str, field: str, source: str, kind: str = "star_tracker"):
    """The class (or factory) ``value`` names: an entry point or ``module:attr``."""
    target = {**BUILTIN_TARGETS.get(kind, {}), **entry_points(kind)}.get(value, value)
    if not _is_target(target):
        raise ConfigError(field, value, '"package.module:Class" or a registered name', source)
    mod_name, _, attr = target.partition(":")
    here = str(Path(source).resolve().parent) if source and Path(source).is_file() else None
    added = here is not None and here not in sys.path
    if added:
        sys.path.insert(0, here)  # a module beside the scenario file
    try:
        module = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ConfigError(
            field, value, f"an importable module ({exc}; looked beside {source} too)", source
        ) from None
    except Exception as exc:  # the plugin's own module failed while importing
        raise PluginError(
            f"{source}: {field} = {value!r}: importing {mod_name} failed: {exc!r}"
        ) from exc
    finally:
        if added:
            sys.path.remove(here)
    obj = getattr(module, attr, None)
    if obj is None or not callable(obj):
        raise ConfigError(field, value, f"a class or factory in {mod_name} (no {attr!r})", source)
    return obj


def build_star_tracker(settings, context):
    """The star tracker a scenario's ``[star_tracker]`` names (module docstring), built."""
    from citlalli.startracker.interfaces import StarTrackerPlugin

    source = context.source
    if settings.plugin == "builtin":
        from citlalli.startracker.tracker import StarTracker

        return StarTracker(context.camera, context.solver, context.mount, context.config)
    if settings.plugin == "external":
        from citlalli.startracker.external import ExternalTracker

        ext = settings.external
        if ext is None:
            raise ConfigError("star_tracker.external", None, "a table with a command", source)
        cwd = str(Path(source).resolve().parent) if Path(source).is_file() else None
        return ExternalTracker(
            context, list(ext.command), ext.timeout_s, ext.startup_timeout_s,
            ext.max_timeouts, ext.latency, cwd=cwd, transport=ext.transport, pixels=ext.pixels,
            protocol=ext.protocol, bind=ext.bind, port=ext.port, realtime=ext.realtime,
        )  # fmt: skip
    return build_plugin(
        "star_tracker", settings.plugin, settings.options, context, StarTrackerPlugin,
        "mode and process_frame(frame) (citlalli.startracker.interfaces.StarTrackerPlugin)",
    )  # fmt: skip


def build_plugin(kind: str, plugin: str, options, context, protocol, needs: str):
    """``plugin`` (a ``module:Class`` or a registered name) built as ``Class(context,
    **options)`` and checked against ``protocol``; errors name the file and field."""
    source = context.source
    field = f"{kind}.plugin"
    factory = resolve(plugin, field, source, kind)
    options = dict(options)
    try:
        inspect.signature(factory).bind(context, **options)
    except TypeError as exc:
        raise ConfigError(
            f"{kind}.options", options, f"what {plugin} takes ({exc})", source
        ) from None
    except ValueError:  # no signature to read (a compiled callable): let the call tell
        pass
    try:
        obj = factory(context, **options)
    except (ConfigError, PluginError):
        raise
    except Exception as exc:
        raise PluginError(f"{source}: {field} = {plugin!r} failed to build: {exc!r}") from exc
    if not isinstance(obj, protocol):
        raise PluginError(
            f"{source}: {field} = {plugin!r} built a {type(obj).__name__}, which has no {needs}"
        )
    return obj


def parse_choice(t: dict, where: str, kind: str) -> PluginChoice:
    """``plugin`` and ``options`` of a table (other keys are the caller's)."""
    plugin = check_plugin_name(t.get("plugin", "builtin"), f"{where}.plugin", kind)
    opts = t.get("options", {})
    if not isinstance(opts, dict):
        raise ConfigError(f"{where}.options", opts, "a table of keyword arguments")
    if opts and plugin == "builtin":
        raise ConfigError(f"{where}.options", opts, "only with a plugin class")
    return PluginChoice(plugin, tuple(opts.items()))


def parse_sensors(entries, where: str = "sensors") -> tuple[SensorChoice, ...]:
    """Validate the ``[[sensors]]`` array of tables."""
    if not isinstance(entries, list):
        raise ConfigError(where, entries, "an array of tables ([[sensors]])")
    out = []
    for k, t in enumerate(entries):
        w = f"{where}[{k}]"
        if not isinstance(t, dict):
            raise ConfigError(w, t, "a table")
        for key in t:
            if key not in ("plugin", "rate_hz", "options"):
                raise ConfigError(f"{w}.{key}", t[key], "one of the keys plugin, rate_hz, options")
        if "plugin" not in t:
            raise ConfigError(f"{w}.plugin", None, "a sensor: " + ", ".join(available("sensors")))
        plugin = check_plugin_name(t["plugin"], f"{w}.plugin", "sensors")
        opts = t.get("options", {})
        if not isinstance(opts, dict):
            raise ConfigError(f"{w}.options", opts, "a table of keyword arguments")
        rate = check_range(f"{w}.rate_hz", t.get("rate_hz", 1.0), 0.0, 100.0, lo_open=True)
        out.append(SensorChoice(plugin, rate, tuple(opts.items())))
    return tuple(out)
