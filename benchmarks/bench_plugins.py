"""What plugins cost: the reference loop next to the compiled one, the loop's time per frame
around a Python tracker plugin, and the round trip to an out-of-process tracker beyond its own
compute time (the reference client and the C client, socket and shared-memory frames).

Run: ``python benchmarks/bench_plugins.py`` (or ``citlalli bench plugins``).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from citlalli.scenarios.app.bench.plugins import bench_plugins, print_plugins  # noqa: E402

if __name__ == "__main__":
    print_plugins(bench_plugins())
