"""Times Basilisk's published scenario and prints JSON: each run's wall time of
``ExecuteSimulation`` and the simulated time (s).

Run by :mod:`citlalli.scenarios.app.bench.basilisk` as ``python -m
citlalli.scenarios.app.bench.basilisk_child SCRIPT REPEATS`` in a child interpreter: Basilisk
bundles its own MuJoCo, which cannot share a process with ours (nothing here imports it).
"""

import importlib.util
import json
import os
import sys
import time


def main(argv: list[str]) -> int:
    os.environ.setdefault("MPLBACKEND", "Agg")  # the scenario imports pyplot
    from Basilisk.utilities import SimulationBaseClass

    spec = importlib.util.spec_from_file_location("bsk_rw_feedback", argv[0])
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
    for _ in range(int(argv[1])):
        module.run(False, False, False)
    print(json.dumps(runs))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
