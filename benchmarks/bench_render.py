"""Median time of a full 1024 x 1024 star-camera frame with noise, on one core.

Run: ``python benchmarks/bench_render.py`` (or ``citlalli bench render``).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from citlalli.scenarios.app.bench.render import bench_render, print_render  # noqa: E402

if __name__ == "__main__":
    for preset in ("narrow-10deg", "wide-20deg"):
        print_render(bench_render(preset, 100))
