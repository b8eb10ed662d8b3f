"""When things happen in a run: the loop's tick and the ticks between frames, control,
logging and environment updates, and the ticks at which Python steps in.

The loop ticks at the fastest of the controller, tracker and logging rates, in whole physics
steps (``docs/closed-loop.md``); the gyro samples at its own rate inside the physics steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from citlalli.scenarios.schema import Scenario, check_step_and_rates
from citlalli.sim.world import World


@dataclass(frozen=True)
class Schedule:
    """A run's clock.

    Attributes
    ----------
    dt
        The physics step (s).
    steps, tick
        Physics steps per tick, and the tick (s).
    n_ticks
        Ticks in the run.
    frame_every, ctrl_every, log_every, env_every
        Ticks between star frames (of the first head), controller commands, recording rows
        and environment updates (``environment_dt_s``).
    head_frame_every
        Ticks between each star-tracker head's frames, the first first.
    """

    dt: float
    steps: int
    tick: float
    n_ticks: int
    frame_every: int
    ctrl_every: int
    log_every: int
    env_every: int
    head_frame_every: tuple[int, ...] = ()

    @classmethod
    def of(cls, sc: Scenario, world: World) -> Schedule:
        """The schedule of ``sc`` on ``world``'s physics step (rates checked: a scenario built in
        code rather than loaded from a file is checked here)."""
        dt = world.dt
        heads_hz = tuple(h.rate_hz for h in sc.more_heads)
        check_step_and_rates(dt, sc.star_tracker.rate_hz, sc.controller.rate_hz,
                             sc.logging.rate_hz, heads_hz=heads_hz)  # fmt: skip
        tick_hz = max(sc.controller.rate_hz, sc.star_tracker.rate_hz, *heads_hz, sc.logging.rate_hz)
        steps = max(1, int(round(1.0 / (tick_hz * dt))))
        tick = steps * dt

        def every(rate_hz: float) -> int:
            return max(1, int(round(1.0 / (rate_hz * tick))))

        return cls(
            dt=dt,
            steps=steps,
            tick=tick,
            n_ticks=int(round(sc.duration_s / tick)),  # >= 1: Scenario.__post_init__ checks
            frame_every=every(sc.star_tracker.rate_hz),
            ctrl_every=every(sc.controller.rate_hz),
            log_every=every(sc.logging.rate_hz),
            env_every=max(1, int(round(world.config.environment_dt_s / tick))),
            head_frame_every=tuple(every(h.rate_hz) for h in sc.heads),
        )

    def wheel_failures(self, sc: Scenario) -> dict[int, list]:
        """The scenario's wheel failures by the tick they start at (within the run)."""
        out: dict[int, list] = {}
        for f in sc.faults:
            if f.kind == "wheel_failure":
                k = int(math.floor((f.t_s + 1e-9) / self.tick))
                if k < self.n_ticks:
                    out.setdefault(k, []).append(f)
        return out

    def stops(self, python_every: int, failures: dict[int, list]) -> list[int]:
        """The ticks at which Python steps in (every ``python_every`` and at each failure),
        ending with ``n_ticks``."""
        return sorted(set(range(0, self.n_ticks, python_every)) | set(failures)) + [self.n_ticks]
