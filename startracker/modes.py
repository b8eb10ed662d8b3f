"""The star tracker's two modes and the rule that moves between them.

A tracker is ``LOST_IN_SPACE`` until a frame gives a verified solution, then ``TRACKING``;
after ``lost_after`` frames in a row without one it falls back to ``LOST_IN_SPACE`` (the
handoffs of ``docs/startracker.md``). The rule is written once, as two compiled functions on a
counter vector, so the image tracker (:class:`~.tracker.StarTracker`), the vector model
(:mod:`~.vector_model`, also inside the compiled closed loop) and plugins that want the same
behaviour (:class:`ModeLogic`) share it.

Counter layout (int64): ``[mode code, misses in a row, handoffs LIS -> tracking,
handoffs tracking -> LIS]``; the mode code indexes :data:`MODES`.

>>> m = ModeLogic(lost_after=2)
>>> m.hit(); m.mode.value
'TRACKING'
>>> m.miss(), m.mode.value  # one miss: still tracking
(False, 'TRACKING')
>>> m.miss(), m.mode.value  # the second in a row: lost
(True, 'LIS')
"""

from __future__ import annotations

import enum

import numpy as np

from citlalli.jit import njit


class Mode(enum.Enum):
    LOST_IN_SPACE = "LIS"
    TRACKING = "TRACKING"


#: Mode codes: index into this tuple.
MODES = (Mode.LOST_IN_SPACE, Mode.TRACKING)
C_MODE, C_MISSES, C_TO_TRACKING, C_TO_LIS, COUNTERS_SIZE = 0, 1, 2, 3, 4


@njit(cache=True)
def tracker_miss(counters: np.ndarray, lost_after: int) -> bool:
    """A frame without a solution; True if it sends the tracker back to lost-in-space."""
    counters[C_MISSES] += 1
    if counters[C_MODE] == 1 and counters[C_MISSES] >= lost_after:
        counters[C_MODE] = 0
        counters[C_TO_LIS] += 1
        return True
    return False


@njit(cache=True)
def tracker_hit(counters: np.ndarray) -> None:
    """A frame with a verified solution: tracking from now on."""
    if counters[C_MODE] == 0:
        counters[C_TO_TRACKING] += 1
    counters[C_MODE] = 1
    counters[C_MISSES] = 0


class ModeLogic:
    """The mode rule on its own counters (module docstring)."""

    def __init__(self, lost_after: int = 3, counters: np.ndarray | None = None):
        self.lost_after = int(lost_after)
        self.counters = np.zeros(COUNTERS_SIZE, np.int64) if counters is None else counters

    @property
    def mode(self) -> Mode:
        return MODES[int(self.counters[C_MODE])]

    @property
    def handoffs_lis_to_tracking(self) -> int:
        return int(self.counters[C_TO_TRACKING])

    @property
    def handoffs_tracking_to_lis(self) -> int:
        return int(self.counters[C_TO_LIS])

    def hit(self) -> None:
        """A verified solution."""
        tracker_hit(self.counters)

    def miss(self) -> bool:
        """No solution; True if the tracker just lost track."""
        return bool(tracker_miss(self.counters, self.lost_after))

    def reset(self) -> None:
        """Back to lost-in-space (handoff counts kept)."""
        self.counters[C_MODE] = 0
        self.counters[C_MISSES] = 0


class ModeCounted:
    """For a tracker that keeps a :class:`ModeLogic` in ``self.modes``: its mode and handoff
    counts as attributes."""

    modes: ModeLogic

    @property
    def mode(self) -> Mode:
        """The mode the next frame will be processed in."""
        return self.modes.mode

    @property
    def handoffs_lis_to_tracking(self) -> int:
        return self.modes.handoffs_lis_to_tracking

    @property
    def handoffs_tracking_to_lis(self) -> int:
        return self.modes.handoffs_tracking_to_lis
