"""Hostile input and faults: a clear one-line error or a correct result, never a traceback,
never a silently wrong result, and nothing written before is lost (docs/reliability.md).

Property-based (Hypothesis, derandomized so that CI is reproducible) over the command-line
arguments, the scenario schema, scenario files and the image loader; and fault tests that
damage cache entries, kill cache builds, and interrupt recordings and campaigns.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import math
import os
import pkgutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from citlalli.errors import ConfigError, PluginError
from citlalli.scenarios.app.cli import main

FAST = settings(
    derandomize=True,
    deadline=None,
    max_examples=40,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
NON_FINITE = (math.nan, math.inf, -math.inf)
# The command line as a process, with Ctrl-C handled as at a terminal even when the tests run
# where SIGINT is ignored (a background job inherits SIG_IGN, and Python keeps it).
CLI = [
    sys.executable,
    "-c",
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "from citlalli.scenarios.app.cli import main; sys.exit(main(sys.argv[1:]))",
]


def one_line_error(err: str) -> bool:
    lines = [ln for ln in err.splitlines() if ln.strip()]
    return len(lines) == 1 and lines[0].startswith("citlalli") and "Traceback" not in err


# --------------------------------------------------------------------------------------------
# Numbers: every configuration dataclass refuses NaN and infinities from the Python API.


def _config_classes():
    out = []
    for pkg in (
        "citlalli.sim",
        "citlalli.startracker",
        "citlalli.startracker.identify",
        "citlalli.estimators",
        "citlalli.scenarios",
    ):
        for m in pkgutil.iter_modules(importlib.import_module(pkg).__path__):
            mod = importlib.import_module(f"{pkg}.{m.name}")
            for obj in vars(mod).values():
                if (
                    isinstance(obj, type)
                    and dataclasses.is_dataclass(obj)
                    and obj.__module__ == mod.__name__
                    and obj not in out
                ):
                    try:
                        obj()
                    except TypeError:  # not a configuration (it has required fields)
                        continue
                    out.append(obj)
    return out


CONFIG_FLOATS = [
    (cls, f.name)
    for cls in _config_classes()
    for f in dataclasses.fields(cls)
    if isinstance(getattr(cls(), f.name), float)
]


def test_the_sweep_finds_the_configurations():
    names = {cls.__name__ for cls, _ in CONFIG_FLOATS}
    assert {"KeplerElements", "GyroConfig", "WheelConfig", "LisConfig", "TrackingConfig"} <= names
    assert len(CONFIG_FLOATS) > 80


@pytest.mark.parametrize(
    "cls, name", CONFIG_FLOATS, ids=[f"{c.__name__}.{n}" for c, n in CONFIG_FLOATS]
)
@pytest.mark.parametrize("value", NON_FINITE, ids=["nan", "inf", "-inf"])
def test_configurations_refuse_non_finite_numbers(cls, name, value):
    with pytest.raises(ConfigError, match=name):
        dataclasses.replace(cls(), **{name: value})


@FAST
@given(data=st.data())
def test_configurations_take_or_refuse_any_number_cleanly(data):
    cls, name = data.draw(st.sampled_from(CONFIG_FLOATS))
    value = data.draw(
        st.floats(allow_nan=True, allow_infinity=True) | st.integers(-(10**12), 10**12)
    )
    try:
        obj = dataclasses.replace(cls(), **{name: value})
    except ConfigError:
        return
    assert math.isfinite(getattr(obj, name))


def _api_calls(value):
    from citlalli.sim.world import World, WorldConfig
    from citlalli.startracker.camera import q_ic_from_pointing

    return {
        "World(q_ib)": lambda: World(WorldConfig(), q_ib=(value, 0.0, 0.0, 1.0)),
        "World(w_b)": lambda: World(WorldConfig(), w_b=(0.0, value, 0.0)),
        "World(wheel speeds)": lambda: World(WorldConfig(), wheel_speeds_rad_s=[value, 0, 0, 0]),
        "q_ic_from_pointing(ra)": lambda: q_ic_from_pointing(value, 0.0),
        "q_ic_from_pointing(roll)": lambda: q_ic_from_pointing(0.0, 0.0, value),
    }


@pytest.mark.parametrize("name", list(_api_calls(0.0)))
@pytest.mark.parametrize("value", NON_FINITE, ids=["nan", "inf", "-inf"])
def test_python_entry_points_refuse_non_finite_numbers(name, value):
    with pytest.raises(ConfigError):
        _api_calls(value)[name]()


def test_the_solver_refuses_non_finite_centroids(solver):
    from citlalli.startracker.camera import CameraGeometry
    from citlalli.startracker.centroid import Centroids

    uv = np.array([[10.0, 20.0], [math.nan, 5.0], [300.0, 40.0], [50.0, 600.0], [700.0, 700.0]])
    n = len(uv)
    c = Centroids(uv, np.ones(n), np.ones(n), np.ones(n), np.zeros(n, bool), np.zeros(n, bool),
                  1.0, 0.0, (1024, 1024))  # fmt: skip
    with pytest.raises(ConfigError, match="centroids.uv"):
        solver.solve_centroids(c, CameraGeometry.from_fov(10.0, 1024, 1024))


# --------------------------------------------------------------------------------------------
# Scenario files: every numeric leaf of every built-in scenario, set to NaN or infinity, is
# refused naming that field; any mutation of the schema is a ConfigError or a scenario that
# runs.


def _builtin_tables():
    from citlalli.scenarios.schema import builtin_scenarios

    return {name: tomllib.loads(p.read_text()) for name, p in builtin_scenarios().items()}


def _numeric_leaves(d, path=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _numeric_leaves(v, (*path, k))
    elif isinstance(d, list):
        for k, v in enumerate(d):
            yield from _numeric_leaves(v, (*path, k))
    elif isinstance(d, float | int) and not isinstance(d, bool):
        yield path


def _get(d, path):
    try:
        for k in path:
            d = d[k]
    except (KeyError, IndexError, TypeError):
        return None
    return d


def _set(d, path, value):
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value


LEAVES = [
    (name, path)
    for name, table in _builtin_tables().items()
    for path in _numeric_leaves(table)
    if path[0] != "seed"  # an integer field: TOML has no integer NaN
]


@pytest.mark.parametrize(
    "name, path", LEAVES, ids=[f"{n}:{'.'.join(map(str, p))}" for n, p in LEAVES]
)
def test_every_number_in_a_scenario_refuses_nan_and_infinity(name, path):
    from citlalli.scenarios.schema import parse_scenario

    for value in NON_FINITE:
        table = _builtin_tables()[name]
        _set(table, path, value)
        with pytest.raises(ConfigError) as err:
            parse_scenario(table, f"{name}.toml")
        assert f"{name}.toml" in str(err.value)
        leaf = next(str(k) for k in reversed(path) if not isinstance(k, int))
        assert leaf in err.value.field


VALUES = (
    st.floats(allow_nan=True, allow_infinity=True)
    | st.integers(-(2**70), 2**70)
    | st.booleans()
    | st.text(max_size=8)
    | st.lists(st.floats(allow_nan=True) | st.integers(-5, 5), max_size=5)
    | st.dictionaries(st.text(max_size=5), st.integers(), max_size=2)
)


@settings(FAST, max_examples=40)
@given(data=st.data())
def test_mutated_scenarios_are_refused_or_run(data):
    """Any value at any key (or an unknown key) of lis-to-tracking: refused with a
    ConfigError, or a scenario that flies a second with finite results."""
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import parse_scenario, with_overrides

    table = _builtin_tables()["lis-to-tracking"]
    paths = list(_numeric_leaves(table)) + [("star_tracker", "camera"), ("orbit", "tle")]
    path = data.draw(st.sampled_from(paths))
    if not isinstance(path[-1], int) and data.draw(st.booleans()):  # an unknown key
        path = (*path[:-1], data.draw(st.text(min_size=1, max_size=6)))
    original = _get(table, path)
    near = (  # a plausible change as often as a hostile one
        st.floats(0.5, 2.0).map(lambda f: original * f)
        if isinstance(original, int | float) and not isinstance(original, bool)
        else st.nothing()
    )
    _set(table, path, data.draw(VALUES | near | near))
    try:
        sc = with_overrides(parse_scenario(table, "x.toml"), 1.0, None, False)
        summary = Runner(sc).run().to_dict()
    except (ConfigError, PluginError):
        event("refused")
        return
    event("flew")
    assert summary["duration_s"] > 0
    for key in ("knowledge_rms_cross_arcsec", "nees_mean", "pointing_rms_deg"):
        v = summary[key]
        assert v is None or math.isfinite(v)


@FAST
@given(raw=st.binary(max_size=300))
def test_any_bytes_as_a_scenario_file_are_a_clear_error_or_a_scenario(raw, tmp_path):
    from citlalli.scenarios.schema import load_scenario

    path = tmp_path / "s.toml"
    path.write_bytes(b'name = "x"\n' + raw)
    try:
        load_scenario(str(path))
    except ConfigError as exc:
        assert str(path) in str(exc)


def test_scenario_files_in_other_encodings_name_the_file_and_line(tmp_path, capsys):
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes('name = "x"\ndescription = "café"\n'.encode("latin-1"))
    assert main(["run", str(latin1), "--out", ""]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "latin1.toml" in err and "line 2" in err and "UTF-8" in err
    bom = tmp_path / "bom.toml"  # UTF-8 with a byte-order mark, as Windows editors write
    bom.write_bytes('\ufeffname = "x"\nduration_s = 1.0\n'.encode())
    from citlalli.scenarios.schema import load_scenario

    assert load_scenario(str(bom)).name == "x"
    assert main(["run", str(tmp_path), "--out", ""]) == 2  # a folder
    assert one_line_error(capsys.readouterr().err)


def test_nan_altitude_in_a_scenario_is_refused(tmp_path, capsys):
    path = tmp_path / "nan.toml"
    path.write_text('name = "x"\n[orbit]\naltitude_km = nan\n')
    assert main(["run", str(path), "--no-images", "--out", ""]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "orbit.altitude_km" in err


# --------------------------------------------------------------------------------------------
# The command line: any value of any numeric option is parsed or refused in one line.

RENDER = ["render", "--ra-deg", "10", "--dec-deg", "20", "--width", "64", "--height", "48"]
OPTIONS = {
    "render": ["--ra-deg", "--dec-deg", "--roll-deg", "--fov-deg", "--mag-limit", "--gamma",
               "--psf-sigma-px", "--exposure-s", "--seed"],
    "run": ["--duration-s", "--seed"],
    "montecarlo": ["-n", "--workers", "--duration-s"],
    "solve": ["--fov-deg", "--mag-limit"],
    "db build": ["--fov-min-deg", "--fov-max-deg", "--mag-limit", "--pattern-stars"],
    "demo": ["--duration-s", "--seed"],
    "bench": ["--cases", "--duration-s", "--frames"],
}  # fmt: skip
BAD_TEXT = st.sampled_from(
    ["nan", "NaN", "inf", "-inf", "1e999", "-1", "0", "", "x", "1,5", "0x10", "-0", "1e-320",
     "1" * 400]
)  # fmt: skip


@settings(FAST, max_examples=60)
@given(data=st.data())
def test_any_numeric_option_is_parsed_or_refused_in_one_line(data, tmp_path, capsys):
    command = data.draw(st.sampled_from(sorted(OPTIONS)))
    option = data.draw(st.sampled_from(OPTIONS[command]))
    text = data.draw(BAD_TEXT | st.floats().map(repr) | st.integers(-(10**20), 10**20).map(str))
    base = {
        "render": [*RENDER, "--out", str(tmp_path / "f.png")],
        "run": ["run", "--no-images", "--out", ""],
        "montecarlo": ["montecarlo", "lis-to-tracking", "-n", "1", "--out", str(tmp_path / "m")],
        "solve": ["solve", str(tmp_path / "missing.png")],
        "db build": ["db", "build"],
        "demo": ["demo"],
        "bench": ["bench", "dynamics"],
    }[command]
    argv = [*base, f"{option}={text}"]
    from citlalli.scenarios.app.cli import build_parser

    try:
        build_parser().parse_args(argv)
    except SystemExit as exc:
        assert exc.code == 2
        err = capsys.readouterr().err
        assert one_line_error(err) and option in err, err
        return
    # Parsed: the value is finite and in range; the commands that are cheap run to the end.
    if command in ("render", "demo"):
        if command == "demo" and float(text) > 5:
            return
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 0 or (rc == 2 and one_line_error(err)), err


# --------------------------------------------------------------------------------------------
# Images: any array to the solver is a result, any file to the loader an image or one line.

DTYPES = st.sampled_from([np.uint8, np.uint16, np.int16, np.int32, np.float32, np.float64, bool])


@st.composite
def images(draw):
    dtype = draw(DTYPES)
    h, w = draw(st.integers(0, 40)), draw(st.integers(0, 40))
    shape = (h, w) + draw(st.sampled_from([(), (1,), (2,), (3,), (4,)]))
    if dtype is bool:
        return np.zeros(shape, bool)
    if np.issubdtype(dtype, np.floating):
        fill = draw(st.sampled_from([0.0, 1.0, math.nan, math.inf, 1e30]))
        a = np.random.default_rng(draw(st.integers(0, 9))).random(shape).astype(dtype)
        if draw(st.booleans()):
            a.flat[:: max(1, a.size // 5 or 1)] = fill
        return a
    info = np.iinfo(dtype)
    value = draw(st.integers(int(info.min), int(info.max)))
    return np.full(shape, value, dtype)


@FAST
@given(image=images())
def test_any_array_is_solved_or_refused_with_a_reason(image, solver):
    res = solver.solve_image(image)
    assert not res.ok  # nothing here has stars: a solution would be a false attitude
    assert res.reason.value in {
        "BAD_IMAGE", "BLANK_IMAGE", "SATURATED", "TOO_FEW_STARS", "NO_MATCH", "TIMEOUT",
    }  # fmt: skip


@pytest.fixture(scope="module")
def star_png(tmp_path_factory):
    path = tmp_path_factory.mktemp("img") / "stars.png"
    assert main(["render", "--ra-deg", "80", "--dec-deg", "10", "--out", str(path)]) == 0
    return path.read_bytes()


@FAST
@given(
    cut=st.integers(0, 20000), flip=st.integers(0, 20000), suffix=st.sampled_from([".png", ".jpg"])
)
def test_damaged_image_files_are_an_image_or_a_one_line_error(
    star_png, cut, flip, suffix, tmp_path
):
    from citlalli.scenarios.app.solve_cli import read_image

    raw = bytearray(star_png[: max(cut, 8)] if cut < len(star_png) else star_png)
    if flip < len(raw):
        raw[flip] ^= 0x55
    path = tmp_path / f"d{suffix}"
    path.write_bytes(bytes(raw))
    try:
        img = read_image(str(path))
    except ConfigError as exc:
        assert str(path) in str(exc)
        return
    assert img.ndim in (2, 3) and img.size > 0


def test_a_huge_image_is_refused_by_its_size_before_it_is_decoded(tmp_path, capsys):
    import struct
    import zlib

    # A PNG whose header says 20000 x 20000 (its pixels are missing: never decoded).
    def chunk(kind, data):
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", 20000, 20000, 8, 0, 0, 0, 0)
    path = tmp_path / "huge.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b""))
    assert main(["solve", str(path)]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "400 Mpx" in err and "at most 100 Mpx" in err


# --------------------------------------------------------------------------------------------
# The cache: damaged entries are reported, removed and rebuilt; killed builds leave nothing.


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CITLALLI_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _arrays():
    rng = np.random.default_rng(3)
    return {"a": rng.random((300, 7)), "b": np.arange(5000, dtype=np.int32)}


def _same(x, y):
    return x.keys() == y.keys() and all(np.array_equal(x[k], y[k]) for k in x)


DAMAGE = st.one_of(
    st.tuples(st.just("truncate"), st.integers(0, 40000)),
    st.tuples(st.just("flip"), st.integers(0, 40000)),
    st.tuples(st.just("garbage"), st.integers(0, 100)),
)


def _damage(path: Path, how) -> None:
    kind, n = how
    raw = bytearray(path.read_bytes())
    if kind == "truncate":
        raw = raw[: n % len(raw)]
    elif kind == "flip":
        raw[n % len(raw)] ^= 0xFF
    else:
        raw = bytearray(os.urandom(n))
    path.write_bytes(bytes(raw))


@FAST
@given(how=DAMAGE)
def test_a_damaged_array_entry_is_rebuilt_with_one_note(how, cache, capsys):
    from citlalli.cache import cached_arrays

    built = []

    def build():
        built.append(1)
        return _arrays()

    first = cached_arrays("test", {"k": 1}, build)
    (path,) = cache.glob("test-*.npz")
    _damage(path, how)
    again = cached_arrays("test", {"k": 1}, build)
    assert _same(again, first)
    err = capsys.readouterr().err
    if len(built) == 2:  # detected (a flip inside the zip's padding may change nothing read)
        assert one_line_error(err) and "damaged cache entry" in err and str(path) in err
    assert _same(cached_arrays("test", {"k": 1}, build), first)  # and it is whole again
    assert not capsys.readouterr().err
    path.unlink()


@FAST
@given(how=DAMAGE)
def test_a_damaged_library_file_is_rebuilt_with_one_note(how, cache, capsys):
    from citlalli.cache import cache_dir, cached_file

    payload = np.random.default_rng(5).bytes(30000)
    path = cache_dir() / "lib.bin"

    def load(p):
        return p.read_bytes()

    def save(obj, p):
        p.write_bytes(obj)

    assert cached_file(path, load, lambda: payload, save) == payload
    _damage(path, how)
    assert cached_file(path, load, lambda: payload, save) == payload
    err = capsys.readouterr().err
    if err:
        assert one_line_error(err) and "damaged cache entry" in err
    assert path.read_bytes() == payload
    assert cached_file(path, load, lambda: pytest.fail("rebuilt a whole entry"), save) == payload


@pytest.fixture
def session_cache():
    """The cache folder of this test session (before a test's own ``cache`` replaces it)."""
    from citlalli.cache import cache_dir

    return cache_dir()


def test_the_issue_reproduction_a_truncated_database_no_longer_breaks_solve(
    solver, session_cache, cache, star_png
):
    """``truncate -s 1000000 patterns-*.npz; citlalli solve x.png`` crashed on every call (the
    session's default database is copied in, so that only the damaged one is rebuilt)."""
    import shutil

    import citlalli

    image = cache.parent / "x.png"
    image.write_bytes(star_png)
    shared = session_cache
    cache.mkdir(parents=True, exist_ok=True)
    for p in shared.glob("patterns-*.npz"):  # the default database, if this machine has it
        shutil.copy(p, cache / p.name)
    # The same compiled code as this process (a new cache folder would compile it again).
    env = {
        **os.environ,
        "CITLALLI_CACHE_DIR": str(cache),
        "NUMBA_CACHE_DIR": citlalli.NUMBA_CACHE_DIR,
    }

    def solve():
        return subprocess.run(
            [*CLI, "solve", str(image), "--json"], env=env, capture_output=True, text=True
        )

    assert solve().returncode == 0  # the entry of this version's key, whole
    for path in cache.glob("patterns-*.npz"):
        os.truncate(path, 1_000_000)
    res = solve()
    assert res.returncode == 0 and json.loads(res.stdout)["status"] == "ok"
    assert one_line_error(res.stderr) and "damaged cache entry" in res.stderr
    res = solve()  # and the next call finds a whole entry
    assert res.returncode == 0 and not res.stderr


_BUILDER = """
import sys, numpy as np
from citlalli.cache import cached_arrays
def build():
    return {"x": np.random.default_rng(1).random((8_000_000,)), "y": np.arange(10)}
cached_arrays("big", {"k": 1}, build)
print("done", flush=True)
"""


@pytest.mark.parametrize("delay_s", [0.05, 0.4, 0.8, 1.2])
def test_a_build_killed_at_any_point_leaves_a_whole_entry_or_none(delay_s, cache):
    from citlalli.cache import cache_dir, cached_arrays

    env = {**os.environ, "CITLALLI_CACHE_DIR": str(cache)}
    proc = subprocess.Popen([sys.executable, "-c", _BUILDER], env=env, stdout=subprocess.PIPE)
    time.sleep(delay_s)
    proc.kill()
    proc.wait()
    cache_dir()  # the next process: stale temporaries go
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]
    built = []

    def build():
        built.append(1)
        return {"x": np.random.default_rng(1).random((8_000_000,)), "y": np.arange(10)}

    x = cached_arrays("big", {"k": 1}, build)
    assert x["x"].shape == (8_000_000,) and np.array_equal(x["y"], np.arange(10))
    assert np.array_equal(x["x"], build()["x"])  # the entry read, or rebuilt, is whole


def test_a_build_killed_before_its_rename_is_rebuilt(cache):
    from citlalli.cache import cache_dir, cached_arrays

    env = {**os.environ, "CITLALLI_CACHE_DIR": str(cache)}
    proc = subprocess.Popen([sys.executable, "-c", _BUILDER], env=env, stdout=subprocess.PIPE)
    deadline = time.time() + 60
    while time.time() < deadline and not list(cache.glob(".big-*")):
        time.sleep(0.002)
    proc.kill()
    proc.wait()
    cache_dir()
    assert not [p for p in cache.iterdir() if p.name.startswith(".")]
    x = cached_arrays("big", {"k": 1}, lambda: {"x": np.zeros(3), "y": np.arange(10)})
    assert np.array_equal(x["y"], np.arange(10))


# --------------------------------------------------------------------------------------------
# Interrupts: one line, 130 or 143, the earlier recording untouched, no orphans.


def _wait_for(pred, timeout_s=120.0):
    deadline = time.time() + timeout_s
    while time.time() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interrupted_run_keeps_the_earlier_recording(sig, code, tmp_path):
    keep = tmp_path / "keep.rrd"
    keep.write_bytes(b"an earlier recording")
    proc = subprocess.Popen(
        [*CLI, "run", "--duration-s", "3000", "--out", str(keep)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # Interrupt once the run is writing its recording.
    assert _wait_for(lambda: any(p.name.endswith(".partial") for p in tmp_path.iterdir()))
    time.sleep(0.5)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert one_line_error(err) and "keep.rrd is as it was" in err
    assert keep.read_bytes() == b"an earlier recording"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.rrd"]


@pytest.mark.parametrize("delay_s", [0.8])
def test_a_killed_run_keeps_the_earlier_recording_and_the_next_run_cleans_up(delay_s, tmp_path):
    keep = tmp_path / "keep.rrd"
    keep.write_bytes(b"an earlier recording")
    cmd = [*CLI, "run", "--duration-s", "3000", "--out", str(keep)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert _wait_for(lambda: any(p.name.endswith(".partial") for p in tmp_path.iterdir()))
    time.sleep(delay_s)
    proc.kill()  # SIGKILL: no handler runs
    proc.wait()
    assert keep.read_bytes() == b"an earlier recording"
    res = subprocess.run(
        [*CLI, "run", "--duration-s", "2", "--no-images", "--out", str(keep)], capture_output=True
    )
    assert res.returncode == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.rrd"]  # the stale one is gone
    assert keep.read_bytes()[:4] == b"RRF2"  # the new, complete recording


def test_an_interrupt_that_compiled_code_wrapped_is_still_an_interrupt(tmp_path, monkeypatch):
    """A signal handler that raises inside a numba dispatcher's callback surfaces as
    SystemError("returned a result with an exception set") from the interrupt (seen in CI: a
    SIGTERM became 'process_frame raised' and exit 2). It must stay an interrupt: not a plugin
    error, not a failed Monte Carlo run."""
    from citlalli.errors import interrupt_in
    from citlalli.scenarios.app import montecarlo
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides
    from citlalli.startracker.tracker import StarTracker

    def wrapped():
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as stop:
            raise SystemError("returned a result with an exception set") from stop

    with pytest.raises(SystemError) as err:
        wrapped()
    assert isinstance(interrupt_in(err.value), KeyboardInterrupt)
    assert interrupt_in(ValueError("x")) is None

    def process_frame(self, frame):
        wrapped()

    monkeypatch.setattr(StarTracker, "process_frame", process_frame)
    keep = tmp_path / "keep.rrd"
    keep.write_bytes(b"earlier")
    sc = with_overrides(load_scenario("lis-to-tracking"), 2.0, None, None)
    with pytest.raises(KeyboardInterrupt):
        Runner(sc, recording=str(keep)).run()
    assert keep.read_bytes() == b"earlier" and sorted(p.name for p in tmp_path.iterdir()) == [
        "keep.rrd"
    ]
    with pytest.raises(KeyboardInterrupt):  # a campaign's run: not recorded as a failure
        montecarlo.run_one(sc, 0, 1, 2.0, True)


def test_a_failed_run_keeps_its_partial_recording_beside_the_target(tmp_path, monkeypatch):
    from citlalli.scenarios.engine import runner as runner_module
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides

    sc = with_overrides(load_scenario("lis-to-tracking"), 5.0, None, False)
    r = Runner(sc, recording=str(tmp_path / "r.rrd"))

    def boom(*a, **k):
        raise RuntimeError("a bug")

    monkeypatch.setattr(runner_module.Runner, "_summary", boom)
    with pytest.raises(RuntimeError) as err:
        r.run()
    assert "r.partial.rrd" in "".join(err.value.__notes__)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.partial.rrd"]


def _children(pid: int) -> list[int]:
    out = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout
    return [int(x) for x in out.split()]


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.split(")")[-1].split()[0] != "Z"


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143)])  # Ctrl-C: the same path
def test_an_interrupted_campaign_stops_its_workers_and_resumes(sig, code, tmp_path):
    out = tmp_path / "camp"
    cmd = [*CLI, "montecarlo", "lis-to-tracking", "-n", "6", "--workers", "2",
           "--duration-s", "120", "--out", str(out)]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert _wait_for(lambda: len(_children(proc.pid)) >= 2)
    workers = _children(proc.pid)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert one_line_error(err) and "--resume" in err
    assert _wait_for(lambda: not any(_alive(w) for w in workers), 10.0)
    done = len(list((out / "runs").glob("*.json")))
    assert 0 <= done < 6
    res = subprocess.run([*cmd, "--resume"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    lines = (out / "runs.csv").read_text().strip().splitlines()
    assert len(lines) == 7 and len({ln.split(",")[0] for ln in lines[1:]}) == 6
    # The interrupted and resumed campaign has the numbers of one that was never interrupted.
    from citlalli.scenarios.app.montecarlo import load_rows, run_campaign

    whole = run_campaign("lis-to-tracking", 6, tmp_path / "whole", duration_s=120.0).rows
    volatile = {"wall_s", "real_time_factor"}
    assert [{k: v for k, v in r.items() if k not in volatile} for r in load_rows(out)] == [
        {k: v for k, v in r.items() if k not in volatile} for r in whole
    ]


def test_workers_die_with_a_killed_campaign(tmp_path):
    cmd = [*CLI, "montecarlo", "lis-to-tracking", "-n", "4", "--workers", "2",
           "--duration-s", "600", "--out", str(tmp_path / "c")]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    assert _wait_for(lambda: len(_children(proc.pid)) >= 2)
    workers = _children(proc.pid)
    proc.kill()  # SIGKILL: no handler runs; the workers' parent-death signal does it
    proc.wait()
    assert _wait_for(lambda: not any(_alive(w) for w in workers), 10.0)


# --------------------------------------------------------------------------------------------
# Campaigns: validated before anything is written, fingerprinted, strict JSON, honest status.


def test_bad_campaign_arguments_write_nothing(tmp_path, capsys):
    for extra in (["--duration-s", "nan"], ["--duration-s", "0.01"], ["--scheduler", "bogus"],
                  ["--scheduler", "tcp://127.0.0.1:9"], ["-n", "0"]):  # fmt: skip
        out = tmp_path / "m"
        rc = main(["montecarlo", "lis-to-tracking", "-n", "2", *extra, "--out", str(out)])
        assert rc == 2
        assert one_line_error(capsys.readouterr().err), extra
        assert not out.exists(), extra
        # ... so the same command, corrected, is not blocked by a half-made folder
    assert main(["montecarlo", "lis-to-tracking", "-n", "1", "--duration-s", "1",
                 "--out", str(tmp_path / "m")]) == 0  # fmt: skip


def test_resume_refuses_a_changed_scenario_and_repairs_damaged_runs(tmp_path, capsys):
    from citlalli.scenarios.schema import load_scenario

    sc_path = tmp_path / "s.toml"
    sc_path.write_text(Path(load_scenario("lis-to-tracking").source).read_text())
    out = tmp_path / "c"
    args = ["montecarlo", str(sc_path), "-n", "3", "--duration-s", "2", "--out", str(out)]
    assert main(args) == 0
    (out / "runs" / "1.json").write_text('{"index": 1, "sta')  # torn by hand
    assert main([*args, "--resume"]) == 0
    lines = (out / "runs.csv").read_text().strip().splitlines()
    assert len(lines) == 4 and sorted(ln.split(",")[0] for ln in lines[1:]) == ["0", "1", "2"]
    capsys.readouterr()
    sc_path.write_text(sc_path.read_text().replace("rate_hz = 5.0", "rate_hz = 2.0", 1))
    before = {p.name: p.read_bytes() for p in (out / "runs").iterdir()}
    assert main([*args, "--resume"]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "scenario" in err and "mix two configurations" in err
    assert {p.name: p.read_bytes() for p in (out / "runs").iterdir()} == before
    sc_path.write_text(sc_path.read_text().replace("rate_hz = 2.0", "rate_hz = 5.0", 1))
    assert main([*args[:-4], "--duration-s", "3", "--out", str(out), "--resume"]) == 2
    assert "duration_s" in capsys.readouterr().err


def test_a_campaign_whose_runs_all_fail_exits_1_and_writes_valid_json(tmp_path, capsys):
    from citlalli.scenarios.schema import load_scenario

    sc_path = tmp_path / "fragile.toml"
    text = Path(load_scenario("lis-to-tracking").source).read_text()
    sc_path.write_text(
        text.replace(
            '[dispersions.inertia_rel]\ndist = "normal"\nsigma = 0.05',
            '[dispersions.inertia_rel]\ndist = "uniform"\nlow = -3.0\nhigh = -2.0',
        )
    )
    out = tmp_path / "f"
    rc = main(["montecarlo", str(sc_path), "-n", "2", "--duration-s", "1", "--out", str(out)])
    assert rc == 1
    assert "2 of 2 runs failed" in capsys.readouterr().err

    def no_nan(token):
        raise AssertionError(f"{token} in JSON")

    for p in [out / "campaign.json", out / "report.json", *(out / "runs").glob("*.json")]:
        json.loads(p.read_text(), parse_constant=no_nan)


def test_workers_are_capped_at_the_runs(tmp_path, monkeypatch):
    from citlalli.scenarios.app import montecarlo

    seen = []
    real = montecarlo.ProcessPoolExecutor

    def spy(max_workers, **kw):
        seen.append(max_workers)
        return real(max_workers=max_workers, **kw)

    monkeypatch.setattr(montecarlo, "ProcessPoolExecutor", spy)
    res = montecarlo.run_campaign("lis-to-tracking", 2, tmp_path / "w", workers=16, duration_s=1.0)
    assert res.ran == 2 and seen == [2]


# --------------------------------------------------------------------------------------------
# Resources and degenerate durations.


def test_a_database_that_cannot_fit_is_refused_before_it_is_built(cache, monkeypatch):
    from citlalli import resources
    from citlalli.startracker.identify import database
    from citlalli.startracker.identify.database import DatabaseConfig, load_database

    monkeypatch.setattr(resources, "available_memory_bytes", lambda: 0.5e9)
    monkeypatch.setattr(database, "_build", lambda *a: pytest.fail("started the build"))
    with pytest.raises(ConfigError, match=r"patterns and needs about .* GB, 0.5 GB are available"):
        load_database(DatabaseConfig(fov_min_deg=4.0, mag_limit=7.0, pattern_stars=12))
    assert not list(cache.glob("patterns-*"))


def test_a_frame_that_cannot_fit_is_refused_before_it_is_rendered(monkeypatch, tmp_path, capsys):
    from citlalli import resources

    monkeypatch.setattr(resources, "available_memory_bytes", lambda: 2e9)
    out = tmp_path / "big.png"
    assert main([*RENDER[:5], "--width", "16384", "--height", "16384", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and "16384 x 16384" in err and "2.0 GB are available" in err
    assert not out.exists()


def test_the_database_memory_estimate_bounds_the_build(solver):
    from citlalli.startracker.identify.database import DatabaseConfig, estimate_build

    n, need = estimate_build(DatabaseConfig())
    assert len(solver.db) <= n <= 1.5 * len(solver.db)  # duplicates merged: fewer stored
    assert 0.5e9 < need < 2e9  # measured peak: 0.9 GB


def test_runs_shorter_than_one_tick_are_refused(capsys):
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides

    sc = load_scenario("lis-to-tracking")
    with pytest.raises(ConfigError, match="one loop tick"):
        with_overrides(sc, 0.01)
    with pytest.raises(ConfigError, match="one loop tick"):
        Runner(dataclasses.replace(sc, duration_s=0.04))
    assert main(["demo", "--duration-s", "0.001"]) == 2
    assert one_line_error(capsys.readouterr().err)


def test_main_returns_a_status_for_help_and_usage_errors(capsys):
    assert main(["--help"]) == 0
    capsys.readouterr()
    assert main(["render"]) == 2  # required arguments missing
    assert one_line_error(capsys.readouterr().err)
    assert main(["no-such-command"]) == 2
    assert one_line_error(capsys.readouterr().err)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the drop
def test_an_interrupt_a_destructor_dropped_still_stops_the_run(tmp_path):
    """Python prints and drops an exception raised inside a destructor (numba compiling
    when Ctrl-C lands, say): the command line records each interrupt its handlers raise, and
    the loop raises a dropped one again at its next segment; the earlier recording stays."""
    from citlalli.errors import note_interrupt

    class Dropper:
        def __del__(self):
            raise note_interrupt(KeyboardInterrupt())  # as the SIGINT handler would

    keep = tmp_path / "keep.rrd"
    keep.write_bytes(b"an earlier recording")

    def interrupted_mid_run():
        from citlalli.scenarios.engine import runner as R

        original = R.Runner._run

        def run_with_a_drop(self):
            d = Dropper()
            del d  # "Exception ignored in ...": the interrupt is lost here
            return original(self)

        R.Runner._run = run_with_a_drop
        try:
            return main(["run", "--duration-s", "5", "--out", str(keep), "--no-images"])
        finally:
            R.Runner._run = original

    assert interrupted_mid_run() == 130
    assert keep.read_bytes() == b"an earlier recording"
    assert main(["run", "--duration-s", "1", "--no-images", "--out", ""]) == 0  # cleared


# --------------------------------------------------------------------------------------------
# Hostile scenario values (issue 26, point 8), by class: each is refused before any work with
# one line naming the file and the field (exit status 2).
LIS = Path(__file__).resolve().parents[1] / "scenarios" / "lis-to-tracking.toml"


def _mutated(tmp_path, old: str, new: str) -> Path:
    text = LIS.read_text()
    assert old in text
    p = tmp_path / "hostile.toml"
    p.write_text(text.replace(old, new, 1))
    return p


def _refused(path, field: str, capsys) -> str:
    assert main(["run", str(path), "--no-images", "--duration-s", "1", "--out", ""]) == 2
    err = capsys.readouterr().err
    assert one_line_error(err) and str(path) in err and f"{field} = " in err, err
    return err


def _add(table: str, line: str) -> tuple[str, str]:
    return table, f"{table}\n{line}"


G, C = "[gyro]", "[controller]"


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("raan_deg = 0.0", "raan_deg = 1e30", "orbit.raan_deg"),
        ("raan_deg = 0.0", "raan_deg = 0.0\narg_perigee_deg = -1e20", "orbit.arg_perigee_deg"),
        ("mean_anomaly_deg = 0.0", "mean_anomaly_deg = 1e300", "orbit.mean_anomaly_deg"),
        ("[initial]", "[spacecraft]\ncom_offset_m = [1e9, 0.0, 0.0]\n[initial]",
         "spacecraft.com_offset_m[0]"),
        (*_add(G, "arw_deg_per_rt_h = 1e30"), "gyro.arw_deg_per_rt_h"),
        (*_add(G, "bias_instability_deg_per_h = 1e30"), "gyro.bias_instability_deg_per_h"),
        (*_add(G, "bias_correlation_time_s = 1e300"), "gyro.bias_correlation_time_s"),
        (*_add(G, "rrw_deg_per_h_per_rt_h = 1e30"), "gyro.rrw_deg_per_h_per_rt_h"),
        (*_add(G, "turn_on_bias_deg_per_h = 1e30"), "gyro.turn_on_bias_deg_per_h"),
        (*_add(G, "resolution_deg_per_s = 1e30"), "gyro.resolution_deg_per_s"),
        (*_add(G, "range_deg_per_s = 1e300"), "gyro.range_deg_per_s"),
        (*_add("[star_tracker]", "exclusion_earth_limb_deg = -30.0"),
         "star_tracker.exclusion_earth_limb_deg"),
        ("full_frame_every_s = 10.0", "full_frame_every_s = 0.0",
         "star_tracker.readout.full_frame_every_s"),
        (*_add(C, "detumble_gain = -1.0"), "controller.detumble_gain"),
        (*_add(C, "detumble_gain = 1e300"), "controller.detumble_gain"),
        (*_add(C, "null_space_gain = -5.0"), "controller.null_space_gain"),
        (*_add(C, "null_space_gain = 1e300"), "controller.null_space_gain"),
    ],
)  # fmt: skip
def test_values_without_bounds_are_refused_naming_the_field(tmp_path, capsys, old, new, field):
    _refused(_mutated(tmp_path, old, new), field, capsys)


@pytest.mark.parametrize(
    "old, new, field",
    [
        ("altitude_km = 500.0", "altitude_km = 1e300", "orbit.altitude_km"),  # was OverflowError
        ("altitude_km = 500.0", "semi_major_axis_km = 1e300", "orbit.semi_major_axis_km"),
        ("[gyro]", "[[gyro]]", "gyro"),  # was ValueError from dict()
        ("[controller]", "[[controller]]", "controller"),
        ("[initial]", "[[initial]]", "initial"),  # ([[star_tracker]] is several heads now)
    ],
)
def test_what_raised_a_traceback_is_a_one_line_error(tmp_path, capsys, old, new, field):
    err = _refused(_mutated(tmp_path, old, new), field, capsys)
    if new.startswith("[["):
        assert "not an array of tables" in err


@pytest.mark.parametrize(
    "line, field",
    [
        ("arw_deg_per_rt_h = 0.0", "gyro.arw_deg_per_rt_h"),  # was mekf.arw_rad_per_rt_s
        ("scale_factor_ppm = 1e30", "gyro.scale_factor_ppm"),  # was estimator.gyro_scale_...
        ("misalignment_mrad = 1e30", "gyro.misalignment_mrad"),
    ],
)
def test_errors_name_the_field_the_user_wrote(tmp_path, capsys, line, field):
    _refused(_mutated(tmp_path, "[gyro]", f"[gyro]\n{line}"), field, capsys)


@pytest.mark.parametrize("damage", ["truncated index", "empty index", "garbage data"])
def test_a_damaged_compiled_code_cache_file_is_reported_and_rebuilt(tmp_path, damage):
    """numba read its .nbi / .nbc files with pickle and let UnpicklingError or EOFError out of a
    kernel's first call; they are cache misses now, reported like the other cache entries."""
    (tmp_path / "kern.py").write_text(
        "from citlalli.jit import njit\n@njit(cache=True)\ndef twice(x):\n    return 2 * x\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "nb"), "PYTHONPATH": str(tmp_path)}
    env.pop("CITLALLI_JIT", None)

    def call():
        return subprocess.run(
            [sys.executable, "-c", "import kern; print(kern.twice(21))"],
            env=env, capture_output=True, text=True, cwd=tmp_path,
        )  # fmt: skip

    assert call().stdout == "42\n"
    index = next((tmp_path / "nb").rglob("*.nbi"))
    data = next((tmp_path / "nb").rglob("*.nbc"))
    if damage == "truncated index":
        index.write_bytes(index.read_bytes()[:7])
    elif damage == "empty index":
        index.write_bytes(b"")
    else:
        data.write_bytes(b"\x80\x04garbage" * 30)
    res = call()
    assert res.returncode == 0 and res.stdout == "42\n", res.stderr
    assert one_line_error(res.stderr) and "damaged compiled-code cache entry" in res.stderr
    res = call()  # rebuilt: nothing to report
    assert res.returncode == 0 and res.stdout == "42\n" and res.stderr == ""


@pytest.mark.parametrize(
    "tamper",
    [lambda b: b.astype(np.float32), lambda b: b[:-1], lambda b: b.reshape(50, 100),
     lambda b: b.astype(np.int64)],
    ids=["dtype", "shorter", "reshaped", "wider int"],
)  # fmt: skip
def test_an_entry_whose_arrays_changed_under_its_manifest_is_rebuilt(tamper, cache, capsys):
    """The fuzz case: the manifest names the arrays it holds, but one has another shape or
    dtype (the pattern database, the catalogue and the sky cells then raised deep inside);
    the manifest also records each array's dtype and shape now."""
    from citlalli.cache import MANIFEST, cached_arrays

    built = []

    def build():
        built.append(1)
        return _arrays()

    first = cached_arrays("test", {"k": 2}, build)
    (path,) = cache.glob("test-*.npz")
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["b"] = tamper(arrays["b"])
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)  # the same manifest, an array it does not describe
    again = cached_arrays("test", {"k": 2}, build)
    assert len(built) == 2 and _same(again, first)
    err = capsys.readouterr().err
    assert one_line_error(err) and "damaged cache entry" in err and "is not the b;" in err
    assert MANIFEST in arrays and _same(cached_arrays("test", {"k": 2}, build), first)
    path.unlink()


def _damaged_copies(tmp_path) -> list[Path]:
    import cv2

    img = (np.random.default_rng(5).random((100, 120)) * 255).astype(np.uint8)
    out = []
    for ext in ("png", "jpg", "tiff"):
        ok = tmp_path / f"ok.{ext}"
        cv2.imwrite(str(ok), img)
        raw = ok.read_bytes()
        (cut := tmp_path / f"cut.{ext}").write_bytes(raw[: len(raw) // 2])
        flipped = bytearray(raw)
        for i in range(60, len(flipped), 97):
            flipped[i] ^= 0x5A
        (flip := tmp_path / f"flip.{ext}").write_bytes(bytes(flipped))
        out += [cut, flip]
    return out


def test_a_damaged_image_gets_our_line_and_no_decoder_noise(tmp_path):
    """libpng ('bad adaptive filter value'), libjpeg ('Premature end of JPEG file'), libtiff
    through OpenCV ('[ERROR:0@0.3] global grfmt_tiff.cpp ...') and Pillow (a UserWarning) wrote
    to stderr beside our line; they are kept off it (the file descriptor, not just sys.stderr)."""
    import cv2

    tall = tmp_path / "tall.png"
    cv2.imwrite(str(tall), np.full((2000, 1), 7, np.uint8))
    for path in [*_damaged_copies(tmp_path), tall]:
        res = subprocess.run([*CLI, "solve", str(path)], capture_output=True, text=True)
        assert res.returncode in (1, 2), res
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("citlalli"), (path.name, res.stderr)
        if res.returncode == 2:  # refused: the line names the file (the tall one's too)
            assert str(path) in lines[0], lines
    assert "at least 8 x 8 pixels (this one is 1 x 2000)" in lines[0]


# --------------------------------------------------------------------------------------------
# Recovery from faults (issue 26, point 6): after a gyro spike, a blinding or a tracker outage
# the tracker and the estimator are back to steady tracking within 10 s of the fault's end.
SPIKE = Path(__file__).resolve().parents[1] / "examples" / "gyro-spike.toml"


def _recovery_s(fault, solver) -> tuple[float, int, float]:
    """Seconds from the fault's end to the frame after which every frame is a tracked
    solution with no mode change and the knowledge error under 60 arcsec (3x its steady
    level); the mode changes after the fault; the knowledge error at the end (arcsec)."""
    from citlalli.scenarios.engine import state as L
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario

    sc = load_scenario(str(SPIKE))
    end = fault.t_s + fault.duration_s
    sc = dataclasses.replace(sc, faults=(fault,), duration_s=end + 20.0)
    r = Runner(sc, solver=solver)
    r.run()
    fr = r.records.frames[: r.records.frame_n[0]]
    t, mode, norm = fr[:, L.FR_T], fr[:, L.FR_MODE], fr[:, L.FR_NORM]
    good = (mode == 1.0) & (fr[:, L.FR_VALID] == 1.0) & (norm < 60.0)
    bad_after = np.flatnonzero((t >= end) & ~good)
    settled = t[bad_after[-1] + 1] if len(bad_after) else end
    changes = int(np.sum(np.diff(mode[t >= end]) != 0))
    return float(settled - end), changes, float(norm[-1])


@pytest.mark.parametrize(
    "kind, t_s, duration_s, magnitude",
    [("gyro_spike", 12.0, 0.5, 2.0), ("tracker_blinded", 20.0, 5.0, 0.0),
     ("tracker_blinded", 20.0, 60.0, 0.0)],
    ids=["gyro spike 2 deg/s for 0.5 s", "blinded 5 s", "outage 60 s"],
)  # fmt: skip
def test_the_loop_recovers_steady_tracking_within_10_s_of_a_fault(
    solver, kind, t_s, duration_s, magnitude
):
    from citlalli.scenarios.schema import Fault

    fault = Fault(t_s, kind, duration_s, magnitude_deg_s=magnitude)
    recovery_s, changes, final = _recovery_s(fault, solver)
    assert recovery_s < 10.0 and changes <= 1 and final < 30.0, (recovery_s, changes, final)


def test_consistent_rejected_fixes_re_anchor_the_filter_and_inconsistent_ones_do_not():
    from citlalli.estimators import mekf as M
    from citlalli.estimators.mekf_kernels import REANCHOR_AFTER
    from citlalli.rotations import quat_exp, quat_multiply

    R = np.eye(3) * (5e-5) ** 2  # a 10" fix
    truth = np.array([1.0, 0.0, 0.0, 0.0])
    off = quat_multiply(truth, quat_exp(np.radians([1.0, 0.0, 0.0])))  # the estimate, 1 deg off

    def filt():
        f = M.MEKF(M.MekfConfig(4.4e-5, 1.5e-7))
        f.initialize(off, np.eye(3) * (1e-5) ** 2)
        return f

    f = filt()
    results = [f.update_attitude(truth, R).accepted for _ in range(REANCHOR_AFTER)]
    assert results == [False] * REANCHOR_AFTER  # each rejected by the gate ...
    e = np.degrees(np.linalg.norm(attitude_error_of(f.q_ib, truth))) * 3600
    assert e < 1e-6 and np.allclose(f.estimate().P_att_b, R)  # ... and then re-anchored
    assert f.update_attitude(truth, R).accepted  # and the next fix is an update
    # Fixes that disagree with each other (a bad tracker, not a bad estimate): never.
    f = filt()
    for k in range(6):
        q = quat_multiply(truth, quat_exp(np.radians([0.0, 0.5 * (-1) ** k, 0.0])))
        f.update_attitude(q, R)
    assert np.degrees(np.linalg.norm(attitude_error_of(f.q_ib, off))) * 3600 < 1e-6


def attitude_error_of(q_a, q_b):
    from citlalli.rotations import attitude_error

    return attitude_error(q_a, q_b)


@pytest.mark.slow
def test_a_lost_dask_scheduler_is_one_line_and_resume_completes(tmp_path):
    """A Dask scheduler killed mid-campaign: one line that says so (none of distributed's
    tracebacks), the finished runs kept, and --resume completes the campaign."""
    pytest.importorskip("distributed")
    import socket
    import subprocess
    import sys
    import time

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    sched = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
         "--port", str(port), "--no-dashboard"], **quiet,
    )  # fmt: skip
    worker = None
    try:
        addr = f"tcp://127.0.0.1:{port}"
        deadline = time.time() + 60
        while time.time() < deadline:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.2)
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", addr,
                                   "--nthreads", "1", "--no-dashboard"], **quiet)  # fmt: skip
        out = tmp_path / "c"
        cmd = [sys.executable, "-m", "citlalli.scenarios.app.cli", "montecarlo", "lis-to-tracking",
               "-n", "30", "--out", str(out), "--duration-s", "20"]  # fmt: skip
        camp = subprocess.Popen([*cmd, "--scheduler", addr], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)  # fmt: skip
        deadline = time.time() + 240
        while time.time() < deadline and camp.poll() is None:
            if len(list((out / "runs").glob("*.json"))) >= 2:
                break
            time.sleep(0.2)
        sched.kill()
        _, err = camp.communicate(timeout=120)
    finally:
        sched.kill()
        if worker is not None:
            worker.kill()
    lines = err.strip().splitlines()
    assert camp.returncode != 0
    assert len(lines) == 1 and "scheduler" in lines[0] and "lost" in lines[0], err
    kept = len(list((out / "runs").glob("*.json")))
    assert 2 <= kept < 30 and f"{kept} of 30 runs are finished" in lines[0]
    r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert len(list((out / "runs").glob("*.json"))) == 30
