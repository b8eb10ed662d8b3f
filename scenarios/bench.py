"""Benchmarks: print figures, never assert them (``citlalli bench``, ``benchmarks/``).

Each benchmark returns a small dataclass and has a ``print_*`` companion, so the figures in the
docs come from the same code a user runs.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DynamicsBench:
    """Speed of the bare dynamics: MuJoCo RK4 plus all disturbance torques, no sensors."""

    timestep_s: float
    sim_duration_s: float
    wall_s: float
    steps_per_s: float
    real_time_factor: float
    us_per_step: float
    mj_step_only_us: float


def bench_dynamics(sim_duration_s: float = 600.0) -> DynamicsBench:
    """Time ``sim_duration_s`` of the default world with every disturbance on."""
    import mujoco

    from citlalli.sim.world import World, WorldConfig

    world = World(
        WorldConfig(),
        q_ib=(0.9, 0.1, -0.3, 0.3),
        w_b=(0.01, 0.02, -0.01),
        wheel_speeds_rad_s=[100.0, -100.0, 50.0, 0.0],
    )
    n = int(round(sim_duration_s / world.dt))
    world.step(100)  # warm up
    t0 = time.perf_counter()
    world.step(n)
    wall = time.perf_counter() - t0
    t1 = time.perf_counter()
    for _ in range(n // 10):
        mujoco.mj_step(world.model, world.data)
    mj_us = (time.perf_counter() - t1) / max(1, n // 10) * 1e6
    return DynamicsBench(
        timestep_s=world.dt,
        sim_duration_s=n * world.dt,
        wall_s=wall,
        steps_per_s=n / wall,
        real_time_factor=n * world.dt / wall,
        us_per_step=wall / n * 1e6,
        mj_step_only_us=mj_us,
    )


def print_dynamics(b: DynamicsBench) -> None:
    threads = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    print("bare dynamics (MuJoCo RK4 + gravity gradient, drag, SRP, magnetic), one process")
    print(f"  step                 {b.timestep_s * 1e3:.1f} ms  (OPENBLAS_NUM_THREADS={threads})")
    print(f"  simulated            {b.sim_duration_s:.0f} s in {b.wall_s:.2f} s")
    print(f"  steps per second     {b.steps_per_s:,.0f}")
    print(
        f"  time per step        {b.us_per_step:.1f} us  (mj_step alone {b.mj_step_only_us:.1f} us)"
    )
    print(f"  real-time factor     {b.real_time_factor:,.0f}x")


def median_p95_ms(samples_s: list[float]) -> tuple[float, float]:
    a = np.asarray(samples_s) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


@dataclass(frozen=True)
class RenderBench:
    """Time to render one full star-camera frame with noise (one core)."""

    camera: str
    width: int
    height: int
    frames: int
    stars_per_frame: float
    median_ms: float
    p95_ms: float
    median_smeared_ms: float


def bench_render(preset: str = "narrow-10deg", frames: int = 100, seed: int = 0) -> RenderBench:
    """Render ``frames`` frames at random attitudes (still, then at 0.5 deg/s)."""
    from citlalli.random import stream
    from citlalli.rotations import quat_normalize
    from citlalli.startracker.catalog import CatalogConfig, build_catalog
    from citlalli.startracker.render import StarRenderer
    from citlalli.startracker.sensor import star_camera_preset

    cfg = star_camera_preset(preset)
    cat = build_catalog(CatalogConfig(mag_limit=cfg.render_mag_limit))
    renderer = StarRenderer(cfg, cat, stream(seed, "camera_noise"))
    rng = np.random.default_rng(seed)
    qs = quat_normalize(rng.standard_normal((frames, 4)))
    renderer.render(qs[0])  # warm up
    still, smeared, stars = [], [], []
    w = np.radians([0.3, 0.4, 0.0])
    for q in qs:
        t0 = time.perf_counter()
        f = renderer.render(q)
        still.append(time.perf_counter() - t0)
        stars.append(int(f.truth.visible().sum()))
        t0 = time.perf_counter()
        renderer.render(q, w_c=w)
        smeared.append(time.perf_counter() - t0)
    med, p95 = median_p95_ms(still)
    return RenderBench(
        preset,
        cfg.width,
        cfg.height,
        frames,
        float(np.mean(stars)),
        med,
        p95,
        median_p95_ms(smeared)[0],
    )


def print_render(b: RenderBench) -> None:
    print(f"star-camera frame with noise: {b.camera}, {b.width}x{b.height}, {b.frames} attitudes")
    print(f"  stars in view (mean)      {b.stars_per_frame:.0f}")
    print(f"  median / p95              {b.median_ms:.2f} / {b.p95_ms:.2f} ms  (target <= 10 ms)")
    print(f"  median at 0.5 deg/s smear {b.median_smeared_ms:.2f} ms")


@dataclass(frozen=True)
class LisRow:
    """One solver on one centroid set."""

    solver: str
    case: str
    n: int
    success: float
    false_solutions: int
    median_ms: float
    p95_ms: float


#: Solves run untimed before each timed set, for every solver alike.
WARM_UP = 10
#: Timed passes of each condition, the solvers interleaved; the faster pass of each counts.
LIS_PASSES = 2


#: The approximate-FOV condition: the solvers are told a FOV this much too wide, and that it
#: is known to within 10 % (citlalli's ``focal_known=False`` with the hint; tetra3rs's
#: ``fov_max_error_deg``).
FOV_HINT_ERROR = 0.05
FOV_TOLERANCE = 0.10


def _hinted(geometry, error: float):
    """The camera as a user who knows its FOV to ``error`` (relative) describes it."""
    return geometry.with_(fx=geometry.fx / (1.0 + error), fy=geometry.fy / (1.0 + error))


#: ``hint_error`` of an unknown FOV (citlalli tries its range; tetra3rs is told the middle of
#: its 8-30 deg database with no tolerance).
UNKNOWN_FOV = "unknown"
UNKNOWN_FOV_ESTIMATE_DEG = 19.0
#: The camera of the unknown-FOV rows (none of ``FOV_GUESSES_DEG``: no head start).
UNKNOWN_CAMERA_FOV_DEG = 12.5
#: Cameras of the approximate-FOV rows besides the 15 deg one: the database's range.
OTHER_CAMERA_FOVS_DEG = (8.0, 20.0, 30.0)


def _run_citlalli(solver, cases, geometry, hint_error: float | str | None = None):
    """``hint_error``: None, the focal length known; a number, the FOV told that much off
    (the solver fits the focal length: ``solve_centroids_fov``, as ``citlalli solve --fov-deg``);
    :data:`UNKNOWN_FOV`, no FOV at all."""
    from citlalli.scenarios.lis_cases import classify
    from citlalli.startracker.centroid import Centroids

    shape = (geometry.height, geometry.width)

    def solve(cents):
        if hint_error is None:
            return solver.solve_centroids(cents, geometry)
        fov = None if hint_error == UNKNOWN_FOV else _hinted(geometry, hint_error).fov_deg
        return solver.solve_centroids_fov(cents, shape, fov)

    ok = false = 0
    times = []
    for c in cases[:WARM_UP]:  # untimed: caches and compiled code loaded, as for the peers
        solve(Centroids.from_pixels(c.uv, shape))
    for c in cases:
        cents = Centroids.from_pixels(c.uv, shape)
        t0 = time.perf_counter()
        res = solve(cents)
        times.append(time.perf_counter() - t0)
        if res.ok:
            if classify(c.q_ic, res.attitude) == "ok":
                ok += 1
            else:
                false += 1
    return ok, false, times


def _run_tetra3rs(db, cases, geometry, hint_error: float | str | None = None):
    """As :func:`_run_citlalli`; with ``hint_error`` tetra3rs is told the same wrong FOV and
    :data:`FOV_TOLERANCE` of it as its ``fov_max_error_deg``."""
    from citlalli.rotations import quat_to_matrix
    from citlalli.startracker.catalog import radec_to_unit

    kw = {"fov_estimate_deg": geometry.fov_deg, "image_width": geometry.width,
          "image_height": geometry.height, "solve_timeout_ms": 5000}  # fmt: skip
    if hint_error == UNKNOWN_FOV:
        kw["fov_estimate_deg"] = UNKNOWN_FOV_ESTIMATE_DEG
    elif hint_error is not None:
        told = _hinted(geometry, hint_error).fov_deg
        kw["fov_estimate_deg"], kw["fov_max_error_deg"] = told, FOV_TOLERANCE * told
    ok = false = 0
    times = []
    for c in cases[:WARM_UP]:
        db.solve_from_centroids(c.uv - np.array([geometry.cx, geometry.cy]), **kw)
    for c in cases:
        xy = c.uv - np.array([geometry.cx, geometry.cy])
        t0 = time.perf_counter()
        res = db.solve_from_centroids(xy, **kw)
        times.append(time.perf_counter() - t0)
        if getattr(res, "ra_deg", None) is not None:
            z = quat_to_matrix(c.q_ic)[:, 2]
            b = radec_to_unit(np.radians(res.ra_deg), np.radians(res.dec_deg))
            if np.degrees(np.arccos(min(1.0, float(z @ b)))) < 0.1:
                ok += 1
            else:
                false += 1
    return ok, false, times


def bench_lis(n: int = 500, seed: int = 1) -> tuple[list[LisRow], dict]:
    """Lost-in-space from the same centroid sets: citlalli, and tetra3rs when installed."""
    import importlib.util

    from citlalli.scenarios.lis_cases import make_cases
    from citlalli.startracker.catalog import CatalogConfig, build_catalog
    from citlalli.startracker.identify.database import DatabaseConfig, load_database
    from citlalli.startracker.sensor import star_camera_preset
    from citlalli.startracker.solver import Solver

    geometry = star_camera_preset("lis-15deg").geometry()
    cat = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))
    db = load_database(DatabaseConfig())
    solver = Solver(db)
    rng = np.random.default_rng(seed)
    sets = {
        "10% dropped, 2-3 false": make_cases(cat, geometry, n, seed, drop=0.1, false_stars=(2, 3)),
        "30% dropped, 5 false": make_cases(
            cat, geometry, n, seed + 1, drop=0.3, false_stars=(5, 5)
        ),
        "clean": make_cases(cat, geometry, n, seed + 2, drop=0.0, false_stars=(0, 0)),
    }
    noise = [rng.uniform([0, 0], [geometry.width, geometry.height], (30, 2)) for _ in range(50)]
    peers = {}
    if importlib.util.find_spec("tetra3rs") is not None:
        from citlalli.startracker.tetra3rs_tracker import tetra3rs_database

        peers["tetra3rs"] = tetra3rs_database(8.0, 30.0)
    rows = []
    runs = [(name, cases, None) for name, cases in sets.items()]
    # An approximate FOV (what a user of a real camera knows), on a clean and a hard set.
    hint = f"FOV told {100 * FOV_HINT_ERROR:.0f}% off (10% tol)"
    runs += [
        (f"clean, {hint}", sets["clean"], FOV_HINT_ERROR),
        (f"30%/5 false, {hint}", sets["30% dropped, 5 false"], FOV_HINT_ERROR),
    ]
    # No FOV at all, from a camera whose FOV is none of the solver's first guesses.
    g_unknown = geometry.from_fov(UNKNOWN_CAMERA_FOV_DEG, geometry.width, geometry.height)
    unknown_sets = {
        "clean": make_cases(cat, g_unknown, n, seed + 3, drop=0.0, false_stars=(0, 0)),
        "30%/5 false": make_cases(cat, g_unknown, n, seed + 4, drop=0.3, false_stars=(5, 5)),
    }
    runs = [(name, cases, err, geometry) for name, cases, err in runs]
    label = f"FOV unknown ({UNKNOWN_CAMERA_FOV_DEG:g} deg camera)"
    runs += [(f"{k}, {label}", c, UNKNOWN_FOV, g_unknown) for k, c in unknown_sets.items()]
    # The FOV told 5 % off across the range (the database's 8-30 deg), on the hard set.
    for fov in OTHER_CAMERA_FOVS_DEG:
        g = geometry.from_fov(fov, geometry.width, geometry.height)
        cases = make_cases(cat, g, n, seed + 5 + int(fov), drop=0.3, false_stars=(5, 5))
        runs.append((f"30%/5 false, {hint}, {fov:g} deg camera", cases, FOV_HINT_ERROR, g))
    for name, cases, err, g in runs:
        # Each solver twice, interleaved, and the faster pass of each (the VM's speed drifts
        # by tens of per cent within a minute; the answers are the same both times).
        best: dict[str, LisRow] = {}
        for _ in range(LIS_PASSES):
            for who in ("citlalli", *peers):
                if who == "citlalli":
                    ok, false, times = _run_citlalli(solver, cases, g, err)
                else:
                    ok, false, times = _run_tetra3rs(peers[who], cases, g, err)
                row = LisRow(who, name, len(cases), ok / len(cases), false, *median_p95_ms(times))
                if who not in best or row.median_ms < best[who].median_ms:
                    best[who] = row
        rows += list(best.values())
        cedar = os.environ.get("CITLALLI_CEDAR_PYTHON")
        if cedar and err is None:
            ok, false, times = _run_cedar(cedar, cases, g)
            rows.append(
                LisRow("cedar", name, len(cases), ok / len(cases), false, *median_p95_ms(times))
            )
    from citlalli.scenarios.lis_cases import Case

    noise_cases = [Case(np.array([1.0, 0, 0, 0]), uv, 0) for uv in noise]
    ok, false, times = _run_citlalli(solver, noise_cases, geometry)
    rows.append(
        LisRow(
            "citlalli",
            "pure noise (30 spots)",
            len(noise_cases),
            0.0,
            ok + false,
            *median_p95_ms(times),
        )
    )
    for peer, pdb in peers.items():
        ok, false, times = _run_tetra3rs(pdb, noise_cases, geometry)
        rows.append(
            LisRow(
                peer,
                "pure noise (30 spots)",
                len(noise_cases),
                0.0,
                ok + false,
                *median_p95_ms(times),
            )
        )
    rows += _bench_real_photos(solver, peers.get("tetra3rs"))
    extra = {"patterns": len(db), "db_mb": db.size_bytes / 1e6, "db_build_s": db.build_s}
    extra.update(_bench_image_and_tracking(solver, seed))
    return rows, extra


#: The real photos with a reference pointing (``tests/data/real-sky``, their README): file, RA,
#: Dec and horizontal FOV (deg).
REAL_PHOTOS = (
    ("2019-07-29T204726_Alt40_Azi45_Try1.tiff", 355.2067, 58.1529, 11.43),
    ("pleiades.jpg", 56.1812, 25.4600, 10.14),
    ("test_5mp_g100_e50ms.jpg", 303.7775, -1.2889, 10.95),
)


def _real_photo_dir():
    from pathlib import Path

    here = Path(__file__).resolve().parents[1] / "tests" / "data" / "real-sky"
    return here if here.is_dir() else None


def _bench_real_photos(solver, tetra3rs_db, repeats: int = 9) -> list[LisRow]:
    """Image to attitude on the real photos, for citlalli (``solve_image``) and tetra3rs
    (``extract_centroids`` + ``solve_from_centroids``), with the FOV told 5 % off (10 %
    tolerance) and with no FOV (citlalli: none; tetra3rs: 19 deg, the middle of its 8-30 deg
    database, no tolerance). citlalli is given the file's pixels as read (its time includes
    its grey conversion); tetra3rs the same pixels already made grey float32. A solve counts
    when its boresight is within 30 arcsec of the reference. Times: the median over
    ``repeats`` solves of every photo, after an untimed one, the solvers taking turns."""
    import cv2

    from citlalli.startracker.catalog import radec_to_unit

    folder = _real_photo_dir()
    if folder is None:  # an installed package without the tests' data
        return []
    photos = []
    for name, ra, dec, fov in REAL_PHOTOS:
        img = cv2.imread(str(folder / name), cv2.IMREAD_UNCHANGED)
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
        photos.append((img, np.ascontiguousarray(grey, np.float32), ra, dec, fov))

    def close(ra, dec, ra0, dec0) -> bool:
        a = radec_to_unit(np.radians(ra), np.radians(dec))
        b = radec_to_unit(np.radians(ra0), np.radians(dec0))
        return math.degrees(math.acos(min(1.0, float(a @ b)))) * 3600.0 < 30.0

    def ours(photo, hinted):
        img, _, ra0, dec0, fov = photo
        res = solver.solve_image(img, fov_deg=fov * 1.05 if hinted else None)
        return res.ok, res.ok and close(res.ra_deg, res.dec_deg, ra0, dec0)

    def theirs(photo, hinted):
        import tetra3rs

        _, grey, ra0, dec0, fov = photo
        cents = tetra3rs.extract_centroids(grey).centroids
        est = fov * 1.05 if hinted else 19.0
        res = tetra3rs_db.solve_from_centroids(
            cents, fov_estimate_deg=est, image_shape=grey.shape,
            fov_max_error_deg=0.1 * est if hinted else None, solve_timeout_ms=5000,
        )  # fmt: skip
        ra = getattr(res, "ra_deg", None)
        return ra is not None, ra is not None and close(ra, res.dec_deg, ra0, dec0)

    rows = []
    solvers = [("citlalli", ours)] + ([("tetra3rs", theirs)] if tetra3rs_db is not None else [])
    for hinted in (True, False):
        label = "real photos, " + ("FOV told 5% off" if hinted else "no FOV")
        ok = dict.fromkeys(dict(solvers), 0)
        false = dict.fromkeys(dict(solvers), 0)
        times: dict[str, list[float]] = {who: [] for who, _ in solvers}
        for photo in photos:
            for _, solve in solvers:
                solve(photo, hinted)  # untimed
            # The solvers take turns on each repeat: the VM's speed drifts by tens of per cent
            # within seconds, and a photo's solve takes milliseconds.
            for _ in range(repeats):
                for who, solve in solvers:
                    t0 = time.perf_counter()
                    got, right = solve(photo, hinted)
                    times[who].append(time.perf_counter() - t0)
                    ok[who] += right
                    false[who] += got and not right
        for who, _ in solvers:
            n = len(times[who])
            rows.append(LisRow(who, label, n, ok[who] / n, false[who], *median_p95_ms(times[who])))
    return rows


def _bench_image_and_tracking(solver, seed: int) -> dict:
    """Image to attitude (1024x1024 and 1024x768 frames) and tracking updates."""
    from citlalli.random import stream
    from citlalli.rotations import quat_exp, quat_multiply, quat_normalize
    from citlalli.startracker.catalog import CatalogConfig, build_catalog
    from citlalli.startracker.centroid import CentroidConfig
    from citlalli.startracker.render import StarRenderer
    from citlalli.startracker.sensor import star_camera_preset
    from citlalli.startracker.tracker import StarTracker, TrackerConfig
    from citlalli.startracker.tracking import TrackingConfig

    out = {}
    cat = build_catalog(CatalogConfig(mag_limit=7.0))
    rng = np.random.default_rng(seed)
    for label, (w, h) in (("1024x1024", (1024, 1024)), ("1024x768", (1024, 768))):
        cfg = star_camera_preset("lis-15deg", width=w, height=h)
        r = StarRenderer(cfg, cat, stream(seed, "camera_noise"))
        g = cfg.sensor.gain_e_per_dn
        tc = TrackerConfig(
            centroid=CentroidConfig(psf_sigma_px=0.8, gain_e_per_dn=g),
            tracking=TrackingConfig(gain_e_per_dn=g),
        )
        st = StarTracker(r.geometry, solver, config=tc)
        times, okn = [], 0
        for _ in range(60):
            img = r.render(quat_normalize(rng.standard_normal(4))).image
            st.reset()
            t0 = time.perf_counter()
            o = st.process(img, 0.0)
            times.append(time.perf_counter() - t0)
            okn += o.valid
        out[f"image_to_attitude_{label}_ms"] = median_p95_ms(times)
        out[f"image_to_attitude_{label}_success"] = okn / 60
        if label == "1024x1024":
            w_c = np.radians([0.5, 0.3, 0.0])
            # Two passes of 40 frames, the first untimed: its first tracking updates load the
            # tracking kernels and caches (41 ms, then 11 ms, where the others take ~1 ms).
            for _pass in range(2):  # the second overwrites the first's times
                q0 = quat_normalize(rng.standard_normal(4))
                st.reset()
                tt = []
                for k in range(40):
                    q = quat_multiply(q0, quat_exp(w_c * 0.2 * k))
                    img = r.render(q, w_c=w_c).image
                    t0 = time.perf_counter()
                    st.process(img, 0.2 * k, w_b=w_c)
                    if k > 0:
                        tt.append(time.perf_counter() - t0)
            out["tracking_update_ms"] = median_p95_ms(tt)
    return out


def print_lis(rows: list[LisRow], extra: dict) -> None:
    print("lost-in-space from centroids: 15 deg FOV, 1024x1024, mag <= 6.5, 0.3 px centroid noise")
    n_pat, mb, build = extra["patterns"], extra["db_mb"], extra["db_build_s"]
    print(f"  database: {n_pat:,} patterns, {mb:.1f} MB, built in {build:.1f} s")
    head = ("solver", "centroid set", "n", "success", "false", "median ms", "p95 ms")
    print("  {:<10} {:<54} {:>4} {:>8} {:>6} {:>10} {:>8}".format(*head))
    base = {r.case: r for r in rows if r.solver == "citlalli"}
    for r in rows:
        ratio = ""
        if r.solver != "citlalli" and r.case in base and r.median_ms > 0:
            ours = base[r.case]
            ratio = f"  (citlalli / peer median: {ours.median_ms / r.median_ms:.2f}"
            ratio += f", p95: {ours.p95_ms / r.p95_ms:.2f})" if r.p95_ms > 0 else ")"
        cells = (r.solver, r.case, r.n, r.success, r.false_solutions, r.median_ms, r.p95_ms)
        print("  {:<10} {:<54} {:>4} {:>8.4f} {:>6} {:>10.2f} {:>8.2f}".format(*cells) + ratio)
    for k, v in extra.items():
        if k.endswith("_ms"):
            print(f"  {k:<40} median {v[0]:.2f} ms, p95 {v[1]:.2f} ms")
        elif k.endswith("_success"):
            print(f"  {k:<40} {v:.3f}")
    if not any(r.solver != "citlalli" for r in rows):
        print("  (tetra3rs not installed: `pip install tetra3rs` to compare on the same centroids)")
    if not any(r.solver == "cedar" for r in rows):
        print("  (cedar-solve pins numpy < 2: install it in its own venv and point")
        print("   CITLALLI_CEDAR_PYTHON at that venv's python to include it)")


def bench_run(duration_s: float = 120.0, repeats: int = 5) -> dict:
    """Real-time factor of ``lis-to-tracking`` with images (``duration_s``) and with the vector
    tracker (the whole 240 s scenario, ``repeats`` times: one run takes ~0.07 s, which the
    VM's hiccups move by tens of per cent; the median is printed with the spread)."""
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides

    base = load_scenario("lis-to-tracking")
    out = {"step_s": base.spacecraft.timestep_s, "images_duration_s": duration_s}
    # Untimed first, as every solver and loop in these benchmarks: the timed runs find the
    # process in the same state (the database and catalogue in memory, caches filled).
    for readout in ("windowed", "full"):
        Runner(with_overrides(base, duration_s=5.0, images=True, readout=readout)).run()
    for readout in ("windowed", "full"):
        s = Runner(with_overrides(base, duration_s=duration_s, images=True, readout=readout)).run()
        out[f"images_{readout}"] = {
            "rtf": s.real_time_factor,
            "cross_arcsec": s.knowledge_rms_cross_arcsec,
            "roll_arcsec": s.knowledge_rms_roll_arcsec,
            "pixels_read": s.pixels_read_fraction,
        }
    out["images"] = out["images_windowed"]["rtf"]
    sc = with_overrides(base, images=False)
    from dataclasses import replace

    from citlalli.scenarios.schema import EstimatorSettings

    # The plain MEKF and its gyro calibration states, interleaved run by run (the same
    # machine state for each).
    variants = {
        mode: replace(sc, estimator_settings=EstimatorSettings(calibration=mode))
        for mode in ("off", "consider", "estimate")
    }
    solver = None
    rtf: dict[str, list[float]] = {mode: [] for mode in variants}
    for _ in range(repeats):
        for mode, v in variants.items():
            r = Runner(v, solver=solver)
            solver = r.solver
            rtf[mode].append(r.run().real_time_factor)
    out["no_images"] = float(np.median(rtf["off"]))
    out["no_images_all"] = rtf["off"]
    out["no_images_duration_s"] = sc.duration_s
    out["calibration"] = {m: float(np.median(x)) for m, x in rtf.items() if m != "off"}
    return out


def print_run(r: dict) -> None:
    print(
        f"closed loop: lis-to-tracking (5 Hz, 1024x1024 frames, {r['step_s'] * 1e3:.0f} ms "
        "physics RK4, 125 Hz gyro + MEKF, 10 Hz control)"
    )
    for readout, target in (("windowed", "target >= 50x"), ("full", "")):
        x = r[f"images_{readout}"]
        print(
            f"  images, {readout:<8} {x['rtf']:8.1f}x real time  (knowledge RMS cross / roll "
            f'{x["cross_arcsec"]:.1f} / {x["roll_arcsec"]:.1f}", '
            f"{100 * x['pixels_read']:.1f} % of the pixels read"
            + (f"; {target})" if target else ")")
        )
    lo, hi = min(r["no_images_all"]), max(r["no_images_all"])
    print(
        f"  --no-images      {r['no_images']:8.1f}x real time  (median of "
        f"{len(r['no_images_all'])} runs of {r['no_images_duration_s']:.0f} s, {lo:.0f}-{hi:.0f}x)"
    )
    for mode, x in r.get("calibration", {}).items():
        print(
            f"  --no-images, gyro calibration {mode:<8} {x:8.1f}x real time "
            f"({100 * (x / r['no_images'] - 1):+.0f} % against the plain MEKF; target within 25 %)"
        )


#: Times Basilisk's published scenario in a child interpreter (Basilisk bundles its own MuJoCo,
#: which cannot share a process with ours) and prints JSON: each run's wall time of
#: ``ExecuteSimulation`` and the simulated time.
_BASILISK_TIMER = r"""
import importlib.util, json, os, sys, time
os.environ.setdefault("MPLBACKEND", "Agg")  # the scenario imports pyplot
from Basilisk.utilities import SimulationBaseClass
spec = importlib.util.spec_from_file_location("bsk_rw_feedback", sys.argv[1])
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
base = SimulationBaseClass.SimBaseClass
original = base.ExecuteSimulation
runs = []
def timed(self):
    t0 = time.perf_counter()
    original(self)
    runs.append((time.perf_counter() - t0, self.TotalSim.CurrentNanos * 1e-9))
base.ExecuteSimulation = timed
for _ in range(int(sys.argv[2])):
    module.run(False, False, False)
print(json.dumps(runs))
"""


def _basilisk_child(args: list[str], what: str) -> list:
    """Run a Basilisk timing child (this interpreter) and read its JSON runs."""
    import json
    import subprocess
    import sys

    from citlalli.errors import ConfigError

    res = subprocess.run([sys.executable, *args], capture_output=True, text=True)
    if res.returncode != 0:
        last = (res.stderr.strip().splitlines() or ["no output"])[-1]
        raise ConfigError("--vs-basilisk", what, f"a scenario Basilisk runs ({last})")
    return json.loads(res.stdout.strip().splitlines()[-1])


def bench_basilisk(script: str, repeats: int = 5) -> dict:
    """citlalli's ``lis-to-tracking --no-images`` against Basilisk, interleaved run by run
    (Basilisk's published scenario, our twin, citlalli; ``repeats`` rounds) so that the
    virtual machine's drifting speed meets all three alike. Basilisk runs in child
    interpreters of this benchmark run (one process cannot hold both MuJoCo builds), only
    ``SimBaseClass.ExecuteSimulation`` timed (as ``citlalli run`` times only its loop), the
    simulated time read from the simulation (``TotalSim.CurrentNanos``):

    * ``published``: Basilisk's reaction-wheel feedback scenario
      (``scenarioAttitudeFeedbackRW.py``, whose path is ``script``: the ``bsk`` wheel does not
      ship its examples);
    * ``twin``: :mod:`citlalli.scenarios.basilisk_twin`, ``lis-to-tracking`` built from
      Basilisk's modules (with its final pointing error, a check that it flies).

    The ratios are the medians of each round's ratio."""
    import importlib.util
    import json
    import tempfile
    from pathlib import Path

    from citlalli.errors import ConfigError
    from citlalli.scenarios.basilisk_twin import twin_parameters
    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides

    path = Path(script)
    if not path.is_file():
        raise ConfigError("--vs-basilisk", script, "the path of Basilisk's "
                          "examples/scenarioAttitudeFeedbackRW.py")  # fmt: skip
    if importlib.util.find_spec("Basilisk") is None:
        raise ConfigError(
            "--vs-basilisk", script, 'Basilisk installed: pip install "citlalli[basilisk]"'
        )
    sc = with_overrides(load_scenario("lis-to-tracking"), images=False)
    rounds = []
    first = Runner(sc)  # untimed, as in bench_run
    first.run()
    solver = first.solver
    with tempfile.TemporaryDirectory() as tmp:
        params = Path(tmp) / "twin.json"
        params.write_text(json.dumps(twin_parameters()))
        for _ in range(repeats):
            ((wall, sim_s),) = _basilisk_child(["-c", _BASILISK_TIMER, str(path), "1"], script)
            ((t_wall, t_sim, pointing),) = _basilisk_child(
                ["-m", "citlalli.scenarios.basilisk_twin", str(params), "1"], "twin"
            )
            # One untimed run first: the two children have just filled the caches with
            # Basilisk, and a 0.04 s run is timed cold otherwise (3,500x in the rounds against
            # 6,400x alone); the children time only ExecuteSimulation, after their own set-up.
            Runner(sc, solver=solver).run()
            r = Runner(sc, solver=solver)
            solver = r.solver
            ours = r.run().real_time_factor
            rounds.append((sim_s / wall, t_sim / t_wall, ours, sim_s, t_sim, pointing))
    pub, twin, ours = (np.array([x[k] for x in rounds]) for k in range(3))
    return {
        "published": {
            "rtf": float(np.median(pub)),
            "all": pub.tolist(),
            "simulated_s": rounds[0][3],
        },
        "twin": {
            "rtf": float(np.median(twin)),
            "all": twin.tolist(),
            "simulated_s": rounds[0][4],
            "pointing_deg": rounds[0][5],
        },
        "citlalli": {"rtf": float(np.median(ours)), "all": ours.tolist()},
        "ratio_published": float(np.median(ours / pub)),
        "ratio_twin": float(np.median(ours / twin)),
    }


def print_basilisk(b: dict) -> None:
    n = len(b["citlalli"]["all"])
    print(f"  side by side with Basilisk, interleaved run by run ({n} rounds):")
    rows = (
        ("Basilisk scenarioAttitudeFeedbackRW", b["published"]),
        ("Basilisk twin of lis-to-tracking", b["twin"]),
        ("citlalli lis-to-tracking --no-images", b["citlalli"]),
    )
    for name, x in rows:
        lo, hi = min(x["all"]), max(x["all"])
        print(f"    {name:<36} {x['rtf']:8.1f}x real time  (median, {lo:.0f}-{hi:.0f}x)")
    print(
        f"    citlalli / published               {b['ratio_published']:8.2f}  (median of the "
        "rounds' ratios; citlalli also flies a 125 Hz gyro, an MEKF and delayed tracker "
        "outputs; target >= 1)"
    )
    print(
        f"    citlalli / twin                    {b['ratio_twin']:8.2f}  (the twin's final "
        f"pointing error {b['twin']['pointing_deg']:.2f} deg: Basilisk's mrpFeedback has no "
        "wheel-friction feed-forward; target >= 1)"
    )


class _NullTracker:
    """A plugin that answers at once (NO_MATCH): what the loop costs around any plugin."""

    def __init__(self, context):
        from citlalli.startracker.modes import Mode

        self.mode = Mode.LOST_IN_SPACE

    def process_frame(self, frame):
        from citlalli.startracker.messages import TrackerOutput
        from citlalli.startracker.reasons import Reason

        return TrackerOutput(frame.t, self.mode, Reason.NO_MATCH)


def _timed(obj, name: str, sink: list) -> None:
    """Wrap ``obj.name`` to append each call's wall time (s) to ``sink``."""
    f = getattr(obj, name)

    def timed(*a, **kw):
        t0 = time.perf_counter()
        try:
            return f(*a, **kw)
        finally:
            sink.append(time.perf_counter() - t0)

    setattr(obj, name, timed)


def bench_plugins(duration_s: float = 60.0, frames: int = 50) -> dict:
    """What plugins cost: the reference loop's speed next to the compiled loop's (same
    scenario, same numbers), the loop's time per frame around a Python plugin beyond the render
    and the plugin itself, and the round trip to an out-of-process tracker beyond the tracker's
    own compute time (frame transfer included), for the reference client and the C client."""
    import shutil
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from citlalli.scenarios.engine.runner import Runner
    from citlalli.scenarios.schema import load_scenario, with_overrides

    base = load_scenario("lis-to-tracking")
    out: dict = {"duration_s": duration_s}
    sc = with_overrides(base, duration_s=duration_s, images=False)
    solver = None
    for loop in ("compiled", "reference"):
        best = 0.0
        for _ in range(3):
            r = Runner(sc, solver=solver, loop=loop)
            solver = r.solver
            best = max(best, r.run().real_time_factor)
        out[f"{loop}_rtf"] = best
    # The loop around a Python plugin, per frame.
    from dataclasses import replace

    img_sc = with_overrides(base, duration_s=frames / base.star_tracker.rate_hz, images=True)
    r = Runner(img_sc, solver=solver)
    r.parts.tracker = _NullTracker(None)
    t_frame, t_render, t_plugin = [], [], []
    _timed(r.image_frames, "frame", t_frame)
    _timed(r.renderer, "render_body", t_render)
    _timed(r.tracker, "process_frame", t_plugin)
    r.run()
    out["python_plugin_overhead_ms"] = 1e3 * float(
        np.median(np.array(t_frame) - np.array(t_render) - np.array(t_plugin))
    )
    out["render_ms"] = 1e3 * float(np.median(t_render))
    # Out of process: the same rendered frame, many times.
    from citlalli.startracker.external import ExternalTracker
    from citlalli.startracker.messages import StarFrame

    ctx = r.tracker_context
    img = r.renderer.render_body(r.world.q_ib).image
    frame = StarFrame(
        0.0, 0.1, img, r.renderer.config.sensor.gain_e_per_dn, ctx.config.saturation_dn,
        ctx.camera, ctx.mount,
    )  # fmt: skip
    clients = {"reference client (Python)": [sys.executable, "-m", "citlalli.startracker.serve"]}
    cc = shutil.which("cc") or shutil.which("gcc")
    tmp = tempfile.TemporaryDirectory()
    if cc:
        src = Path(__file__).resolve().parents[1] / "examples" / "c-tracker" / "centroid_tracker.c"
        exe = Path(tmp.name) / "centroid_tracker"
        if src.is_file():
            subprocess.run([cc, "-O2", "-o", str(exe), str(src), "-lm"], check=True)
            clients["C client"] = [str(exe)]
    out["external"] = {}
    for name, cmd in clients.items():
        for pixels in ("socket", "shared-memory"):
            ext = ExternalTracker(ctx, cmd, timeout_s=10.0, pixels=pixels)
            try:
                outs = [ext.process_frame(replace(frame, t=0.2 * k)) for k in range(frames + 2)]
            finally:
                ext.close()
            rtt = np.array(ext.round_trips_s[2:])  # past the warm-up
            own = np.array([o.process_ms for o in outs[2:]]) / 1e3
            out["external"][f"{name}, {pixels}"] = {
                "round_trip_ms": 1e3 * float(np.median(rtt)),
                "tracker_ms": 1e3 * float(np.median(own)),
                "overhead_ms": 1e3 * float(np.median(rtt - own)),
            }
    tmp.cleanup()
    out["frame_bytes"] = img.nbytes
    return out


def print_plugins(r: dict) -> None:
    print(f"plugins: lis-to-tracking, {r['duration_s']:.0f} s")
    c, p = r["compiled_rtf"], r["reference_rtf"]
    print(f"  compiled loop (built-in estimator, controller)  {c:8.0f}x real time  (--no-images)")
    print(
        f"  reference loop (any plugin, same numbers)       {p:8.0f}x real time  "
        f"({c / p:.0f}x slower)"
    )
    print(
        f"  loop around a Python tracker plugin, per frame  {r['python_plugin_overhead_ms']:.3f} ms"
        f"  (beyond the render, {r['render_ms']:.1f} ms, and the plugin; target < 1 ms)"
    )
    mb = r["frame_bytes"] / 2**20
    print(
        f"  out of process ({mb:.0f} MiB frames, Unix socket), per frame beyond the tracker's own:"
    )
    for name, e in r["external"].items():
        print(
            f"    {name:<42} {e['overhead_ms']:.3f} ms  (its own {e['tracker_ms']:.1f} ms; "
            "target < 1 ms)"
        )


def bench_montecarlo(n: int = 64, duration_s: float | None = None) -> dict:
    """Campaign throughput on 1 and 2 local workers, and the per-run overhead (``n`` runs of
    the whole scenario by default: a run takes ~0.1 s, so fewer or shorter runs would time the
    process pool's start rather than the campaign)."""
    import tempfile

    from citlalli.scenarios.montecarlo import run_campaign, run_one

    # One untimed run first: imports, the database and the compiled code are loaded once per
    # process, and forked workers inherit them from this one.
    run_one("lis-to-tracking", 0, 0, 1.0, False)
    out = {}
    for workers in (1, 2):
        with tempfile.TemporaryDirectory() as d:
            res = run_campaign("lis-to-tracking", n, d, workers=workers, duration_s=duration_s)
        out[workers] = {
            "wall_s": res.wall_s,
            "runs_per_min": 60.0 * n / res.wall_s,
            "run_wall_s": float(np.mean([r["wall_s"] for r in res.rows])),
        }
    one = out[1]
    out["n"] = n
    out["speedup"] = out[1]["wall_s"] / out[2]["wall_s"]
    # Overhead: campaign time per run beyond the runs' own wall time, single worker.
    out["overhead_per_run_s"] = (one["wall_s"] - n * one["run_wall_s"]) / n
    return out


def print_montecarlo(r: dict) -> None:
    print(f"Monte Carlo: lis-to-tracking, vector tracker, {r['n']} dispersed runs")
    for w in (1, 2):
        rate, one = r[w]["runs_per_min"], r[w]["run_wall_s"]
        print(f"  {w} worker(s)   {rate:7.1f} runs/min  (one run {one:.2f} s)")
    print(f"  speed-up on 2 workers     {r['speedup']:.2f}x  (target >= 1.8x)")
    ms = 1e3 * r["overhead_per_run_s"]
    print(f"  overhead per run          {ms:.0f} ms (writing rows, scheduling)")


#: The centroid sets of ``citlalli bench id``: (label, fov_deg, noise_px, drop, false stars, mag).
ID_CONDITIONS = (
    ("clean 15 deg", 15.0, 0.1, 0.0, 0, 6.5),
    ("noise 1 px", 15.0, 1.0, 0.0, 0, 6.5),
    ("10% dropped, 1 false", 15.0, 0.3, 0.1, 1, 6.5),
    ("30% dropped, 5 false", 15.0, 0.3, 0.3, 5, 6.5),
    ("FOV 8 deg", 8.0, 0.3, 0.0, 0, 6.5),
    ("FOV 20 deg", 20.0, 0.3, 0.0, 0, 6.5),
    ("mag <= 5.5", 15.0, 0.3, 0.0, 0, 5.5),
)


def bench_id(
    n: int = 100, seed: int = 7, algorithms=None, plot: str | None = None
) -> tuple[list[LisRow], dict]:
    """Every lost-in-space strategy (and tetra3rs when installed) on the same centroid sets."""
    import importlib.util
    import math

    from citlalli.scenarios.lis_cases import classify, make_cases
    from citlalli.startracker.camera import CameraGeometry
    from citlalli.startracker.catalog import CatalogConfig, build_catalog
    from citlalli.startracker.identify import LisConfig
    from citlalli.startracker.identify.database import DatabaseConfig, load_database
    from citlalli.startracker.identify.registry import ALGORITHMS, make_identifier

    algorithms = tuple(algorithms or ALGORITHMS)
    db = load_database(DatabaseConfig())
    cat = build_catalog(CatalogConfig(mag_limit=6.5, merge_separation_arcsec=60.0))
    rows: list[LisRow] = []
    sizes: dict = {"tetra": (db.size_bytes / 1e6, db.build_s)}
    identifiers: dict = {}
    peer = None
    if importlib.util.find_spec("tetra3rs") is not None:
        from citlalli.startracker.tetra3rs_tracker import tetra3rs_database

        peer = tetra3rs_database(8.0, 30.0)
    for label, fov, noise, drop, nfalse, mag in ID_CONDITIONS:
        g = CameraGeometry.from_fov(fov, 1024, 1024)
        cases = make_cases(
            cat, g, n, seed, noise_px=noise, drop=drop, false_stars=(nfalse, nfalse), mag_limit=mag
        )
        cfg = LisConfig(centroid_sigma_px=max(0.3, noise))
        for alg in algorithms:
            fov_max = float(math.ceil(fov * 1.02))
            key = (alg, fov_max if alg != "tetra" else 0)
            if key not in identifiers:
                t0 = time.perf_counter()
                identifiers[key] = make_identifier(alg, db, fov_max)
                ident = identifiers[key]
                sub = (
                    getattr(ident, "tdb", None)
                    or getattr(ident, "qe", None)
                    or getattr(ident, "pairs", None)
                )
                if sub is not None:
                    sizes[f"{alg} ({fov_max:.0f} deg)"] = (
                        sub.size_bytes / 1e6,
                        sub.build_s or time.perf_counter() - t0,
                    )
            ident = identifiers[key]
            ok = false = 0
            times = []
            for c in cases:
                v = g.pixels_to_vectors(c.uv)
                t0 = time.perf_counter()
                res = ident.identify(v, c.uv, g, cfg)
                times.append(time.perf_counter() - t0)
                if res.ok:
                    if classify(c.q_ic, res.solution) == "ok":
                        ok += 1
                    else:
                        false += 1
            rows.append(LisRow(alg, label, n, ok / n, false, *median_p95_ms(times)))
        if peer is not None:
            ok, false, times = _run_tetra3rs(peer, cases, g)
            rows.append(LisRow("tetra3rs", label, n, ok / n, false, *median_p95_ms(times)))
        cedar = os.environ.get("CITLALLI_CEDAR_PYTHON")
        if cedar:
            ok, false, times = _run_cedar(cedar, cases, g)
            rows.append(LisRow("cedar-solve", label, n, ok / n, false, *median_p95_ms(times)))
    if plot:
        _plot_id(rows, plot)
    return rows, sizes


def _plot_id(rows: list[LisRow], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = list(dict.fromkeys(r.case for r in rows))
    solvers = list(dict.fromkeys(r.solver for r in rows))
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4))
    x = np.arange(len(cases))
    w = 0.8 / len(solvers)
    for k, s in enumerate(solvers):
        sr = {r.case: r for r in rows if r.solver == s}
        a.bar(x + k * w, [100 * sr[c].success for c in cases], w, label=s)
        b.bar(x + k * w, [sr[c].median_ms for c in cases], w, label=s)
    for ax, lab in ((a, "success %"), (b, "median solve ms")):
        ax.set_xticks(x + 0.4 - w / 2, cases, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(lab)
    b.set_yscale("log")
    a.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def print_id(rows: list[LisRow], sizes: dict) -> None:
    print("lost-in-space strategies on the same centroid sets (1024x1024)")
    head = ("solver", "centroid set", "n", "success", "false", "median ms", "p95 ms")
    print("  {:<18} {:<24} {:>4} {:>8} {:>6} {:>10} {:>8}".format(*head))
    for r in rows:
        cells = (r.solver, r.case, r.n, r.success, r.false_solutions, r.median_ms, r.p95_ms)
        print("  {:<18} {:<24} {:>4} {:>8.3f} {:>6} {:>10.2f} {:>8.2f}".format(*cells))
    print("  databases (MB, build s):")
    for k, (mb, s) in sizes.items():
        print(f"    {k:<34} {mb:8.1f} MB  {s:6.1f} s")


#: Runs in cedar-solve's own environment (it pins numpy < 2): solves the centroid sets of an
#: ``.npz`` with ``tetra3.Tetra3().solve_from_centroids`` and prints JSON.
_CEDAR_BRIDGE = r"""
import json, sys, time
import numpy as np
import tetra3
data = np.load(sys.argv[1], allow_pickle=False)
t3 = tetra3.Tetra3()
size = (int(data["h"]), int(data["w"]))
for k in range(min(int(data["warm"]), int(data["n"]))):  # untimed, as for every solver
    t3.solve_from_centroids(data[f"c{k}"][:, ::-1], size, fov_estimate=float(data["fov"]))
out = []
for k in range(int(data["n"])):
    yx = data[f"c{k}"][:, ::-1]  # tetra3 takes (row, column)
    t0 = time.perf_counter()
    size = (int(data["h"]), int(data["w"]))
    r = t3.solve_from_centroids(yx, size, fov_estimate=float(data["fov"]))
    dt = time.perf_counter() - t0
    out.append({"ra": r.get("RA"), "dec": r.get("Dec"), "s": dt})
print(json.dumps(out))
"""


def _run_cedar(python: str, cases, geometry):
    """The same centroid sets through cedar-solve in its own interpreter (``python``)."""
    import json
    import subprocess
    import tempfile

    from citlalli.rotations import quat_to_matrix
    from citlalli.startracker.catalog import radec_to_unit

    with tempfile.TemporaryDirectory() as d:
        path = f"{d}/cases.npz"
        np.savez(
            path,
            n=len(cases),
            w=geometry.width,
            h=geometry.height,
            fov=geometry.fov_deg,
            warm=WARM_UP,
            **{f"c{k}": c.uv for k, c in enumerate(cases)},
        )
        res = subprocess.run(
            [python, "-c", _CEDAR_BRIDGE, path], capture_output=True, text=True, check=True
        )
    rows = json.loads(res.stdout.strip().splitlines()[-1])
    ok = false = 0
    for c, r in zip(cases, rows, strict=True):
        if r["ra"] is None:
            continue
        z = quat_to_matrix(c.q_ic)[:, 2]
        b = radec_to_unit(np.radians(r["ra"]), np.radians(r["dec"]))
        if np.degrees(np.arccos(min(1.0, float(z @ b)))) < 0.1:
            ok += 1
        else:
            false += 1
    return ok, false, [r["s"] for r in rows]
