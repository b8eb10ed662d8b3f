"""Steps per second and real-time factor of the bare dynamics (all disturbances on).

Run: ``python benchmarks/bench_dynamics.py`` (or ``citlalli bench dynamics``).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from citlalli.scenarios.app.bench.dynamics import bench_dynamics, print_dynamics  # noqa: E402

if __name__ == "__main__":
    print_dynamics(bench_dynamics(600.0))
