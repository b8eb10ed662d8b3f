"""``citlalli bench render``: the time to render one star-camera frame with noise."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from citlalli.scenarios.app.bench.common import median_p95_ms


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
