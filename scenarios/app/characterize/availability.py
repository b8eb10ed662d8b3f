"""Availability over one orbit of the scenario's geometry.

Method. The camera holds the scenario's initial attitude inertially for one orbital period
(from the epoch); every ``step_s`` a frame is rendered with the Sun, the Moon and the Earth
where the orbit and the ephemeris put them (their stray light and occultation, the renderer's
exclusion model) and handed to each tracker's lost-in-space entry. Availability is the share of
those frames that gave an attitude within :data:`~.sky.FALSE_ARCMIN` of the truth (Wilson
interval); the share whose field was free of every exclusion angle is given beside it (the
geometry's bound on any tracker).
"""

from __future__ import annotations

import math

import numpy as np

from citlalli.rotations import attitude_error
from citlalli.scenarios.app.characterize.flights import Environment
from citlalli.scenarios.app.characterize.sky import FALSE_ARCMIN
from citlalli.scenarios.app.characterize.stats import proportion


def measure_availability(sessions: list, env: Environment, progress=None) -> dict[str, dict]:
    """Each tracker's availability along ``env`` (module docstring)."""
    renderer = sessions[0].renderer
    q = env.q_ic0
    ok = {s.name: 0 for s in sessions}
    clear = 0
    n = 0
    for j, t in enumerate(env.t_s):
        frame = renderer.render(q, t=float(t), sun_i=env.sun_i[j], moon_i=env.moon_i[j],
                                r_i=env.r_i[j])  # fmt: skip
        clear += int(not frame.blinded_by)
        for s in sessions:
            out = s.solve(frame.image)
            if out.valid and out.q_ic is not None:
                err = np.linalg.norm(attitude_error(q, out.q_ic)) * 180 / math.pi * 3600
                ok[s.name] += int(err <= FALSE_ARCMIN * 60.0)
        n += 1
        if progress is not None:
            progress(j + 1, len(env.t_s))
    step = float(env.t_s[1] - env.t_s[0]) if len(env.t_s) > 1 else 0.0
    return {
        name: {
            "availability": proportion(k, n).to_dict(),
            "exclusion_free": proportion(clear, n).to_dict(),
            "period_s": env.period_s,
            "step_s": step,
        }
        for name, k in ok.items()
    }
