"""The progress bar of a run on standard error: simulated time and the speed against real time."""

from __future__ import annotations

import sys
import time


class Progress:
    """Redraws ``name [####....] t = ... s  ...x real time`` on stderr, about 50 times a run."""

    def __init__(self, name: str, duration_s: float, wall0: float):
        self.name, self.duration_s, self.wall0 = name, duration_s, wall0
        self.next_t = 0.0

    def update(self, t: float) -> None:
        """Redraw if ``t`` (s) passed the next 2 % of the run."""
        if t >= self.next_t:
            self.draw(t)
            self.next_t += self.duration_s / 50

    def draw(self, t: float) -> None:
        """Redraw at ``t`` (s)."""
        wall = time.perf_counter() - self.wall0
        n = int(30 * t / self.duration_s)
        rtf = t / wall if wall > 0 else 0.0
        print(
            f"\r{self.name} [{'#' * n}{'.' * (30 - n)}] t = {t:7.1f} s  {rtf:6.1f}x real time",
            end="",
            file=sys.stderr,
            flush=True,
        )

    def end(self, t: float) -> None:
        """The last redraw and a new line."""
        self.draw(t)
        print(file=sys.stderr)
