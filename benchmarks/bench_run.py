"""Real-time factor of the closed loop (lis-to-tracking) with images and with --no-images.

Run: ``python benchmarks/bench_run.py`` (or ``citlalli bench run``).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from citlalli.scenarios.app.bench.run import bench_run, print_run  # noqa: E402

if __name__ == "__main__":
    print_run(bench_run(120.0))
