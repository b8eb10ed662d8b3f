"""Time to first fix from lost, at rest and tumbling.

Method. Short closed-loop flights from lost, at rest and tumbling about a random body axis (one
per pointing) at each rate, coasting (no detumbling before the first fix, then the
``mode = "rate"`` entry holds the tumble): the time of the first frame whose attitude is within
:data:`~.sky.FALSE_ARCMIN` of the truth. A flight without one within its length is counted
(``unfixed``), not timed; medians and p95 carry order-statistics intervals.
"""

from __future__ import annotations

import numpy as np

from citlalli.scenarios.app.characterize.flights import FlightRecord, FlightSpec, TrackerSpec
from citlalli.scenarios.app.characterize.sky import FALSE_ARCMIN
from citlalli.scenarios.app.characterize.stats import times


def ttff_flights(
    trackers: list[TrackerSpec],
    rates_deg_s: list[float],
    pointings: list[tuple[float, float, float]],
    seed: int,
    duration_s: float,
) -> list[FlightSpec]:
    """From lost, coasting at each rate about a random body axis (one per pointing)."""
    rng = np.random.default_rng(seed)
    axes = rng.standard_normal((len(pointings), 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    out = []
    for tr in trackers:
        for r in rates_deg_s:
            for j, p in enumerate(pointings):
                w = tuple(float(x) for x in r * axes[j])
                out.append(
                    FlightSpec(
                        f"ttff {r:g} #{j}", tr, duration_s, seed + j, p, w, ((0.0, "rate", w),)
                    )
                )
    return out


def first_correct_fix_s(rec: FlightRecord) -> float | None:
    """The time of the first frame with an attitude within FALSE_ARCMIN of the truth."""
    ok = rec.valid & (np.linalg.norm(np.nan_to_num(rec.meas_error_arcsec, nan=1e9), axis=1)
                      <= FALSE_ARCMIN * 60.0)  # fmt: skip
    k = np.flatnonzero(ok)
    return float(rec.t[k[0]]) if len(k) else None


def ttff_summary(records: list[FlightRecord], rates_deg_s: list[float]) -> dict:
    """Per rate and pooled: times to the first correct fix, and the flights without one."""
    by_rate = []
    pooled = []
    for r in rates_deg_s:
        recs = [x for x in records if x.label.startswith(f"ttff {r:g} ")]
        t = [first_correct_fix_s(x) for x in recs]
        fixed = [v for v in t if v is not None]
        pooled += fixed
        by_rate.append(
            {"rate_deg_s": r, "flights": len(recs), "unfixed": len(t) - len(fixed),
             **times(fixed).to_dict()}
        )  # fmt: skip
    return {"by_rate": by_rate, **times(pooled).to_dict()}
