"""``citlalli bench plugins``: what plugins cost (the reference loop against the compiled one,
the loop around a Python tracker, the round trip to an out-of-process tracker).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np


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
        src = Path(__file__).resolve().parents[3] / "examples" / "c-tracker" / "centroid_tracker.c"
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
