"""What the benchmarks share: the timing summary and the row of a solver on a centroid set."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def median_p95_ms(samples_s: list[float]) -> tuple[float, float]:
    a = np.asarray(samples_s) * 1e3
    return float(np.median(a)), float(np.percentile(a, 95))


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
