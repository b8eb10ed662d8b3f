"""Monte Carlo throughput on 1 vs 2 local workers and the per-run overhead.

Run: ``python benchmarks/bench_montecarlo.py`` (or ``citlalli bench mc``).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from citlalli.scenarios.app.bench.montecarlo import bench_montecarlo, print_montecarlo  # noqa: E402

if __name__ == "__main__":
    print_montecarlo(bench_montecarlo())
