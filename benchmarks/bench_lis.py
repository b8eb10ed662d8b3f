"""Lost-in-space solve time, success and false rates; image to attitude; tracking updates.

Run: ``python benchmarks/bench_lis.py`` (or ``citlalli bench lis``). With ``tetra3rs``
installed (``pip install tetra3rs``) the same centroids go to it and the table shows ratios.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from citlalli.scenarios.app.bench.lis import bench_lis, print_lis  # noqa: E402

if __name__ == "__main__":
    print_lis(*bench_lis(500))
