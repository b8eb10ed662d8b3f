"""Random streams: one ``numpy.random.Generator`` per component, all from the run's seed.

Each component has a fixed stream index, so its stream is ``SeedSequence(seed,
spawn_key=(index,))``, exactly the child ``SeedSequence(seed).spawn(n)[index]`` would give.
Adding or removing a component therefore never changes the numbers another one draws.

>>> a = stream(7, "gyro").standard_normal(2)
>>> b = stream(7, "gyro").standard_normal(2)
>>> bool((a == b).all())
True
"""

from __future__ import annotations

import numpy as np

from citlalli.errors import ConfigError

#: Fixed stream index of every component that draws random numbers. Append only.
STREAMS: dict[str, int] = {
    "gyro": 0,
    "accel": 1,
    "camera_noise": 2,
    "dispersions": 3,
    "wheels": 4,
    "initial_state": 5,
    "tracker": 6,
    "catalog": 7,
    "estimator": 8,
    "controller": 9,
    "sensors": 10,
    "magnetorquers": 11,
    "test": 99,
}


def stream(seed: int, name: str, index: int | None = None) -> np.random.Generator:
    """The generator of component ``name`` for run ``seed``; with ``index``, that of the
    ``index``-th of several components of that name (e.g. the scenario's ``[[sensors]]``)."""
    if name not in STREAMS:
        raise ConfigError("random stream", name, "one of " + ", ".join(STREAMS))
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ConfigError("seed", seed, "an integer >= 0")
    key = (STREAMS[name],) if index is None else (STREAMS[name], int(index))
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=key))
