"""How closely the target has looked like itself while followed: the bar a box must reach to be it.

A fixed colour threshold lets through a look-alike whose colours are merely close. The target's own
likeness on trusted frames says how close the target itself stays; a clean, steady target stays far
closer than its look-alikes come, a target that changes a lot lowers its own bar. A target that grows
or shrinks (a zoom, an approach) changes its colour statistics faster than the record follows, so the bar
drops with the box's size away from the sizes it was recorded at.
"""
import math
from collections import deque
from typing import Deque, Optional

import numpy as np


class OwnLikeness:
    """The target's likeness to its remembered look on its last trusted frames."""

    def __init__(self, frames: int = 100, quantile: float = 0.1, min_frames: int = 30,
                 scale_relief: float = 0.2) -> None:
        self.quantile = quantile
        self.min_frames = min_frames
        self.scale_relief = scale_relief  # bar lowered per unit of |log(side / recorded median side)|
        self._history: Deque[float] = deque(maxlen=frames)
        self._sides: Deque[float] = deque(maxlen=frames)

    def reset(self) -> None:
        """Forget the history (a new target)."""
        self._history.clear()
        self._sides.clear()

    def add(self, likeness: float, side: float) -> None:
        """Fold in a trusted frame's likeness and the box's side (sqrt of its area) on it."""
        self._history.append(float(likeness))
        self._sides.append(max(float(side), 1.0))

    @property
    def floor(self) -> Optional[float]:
        """The low quantile of the history: how unlike itself the target has looked; None too early."""
        if len(self._history) < self.min_frames:
            return None
        return float(np.quantile(np.fromiter(self._history, float), self.quantile))

    def bar(self, minimum: float, slack: Optional[float], side: float) -> float:
        """Return the likeness a box of `side` needs: the floor less `slack` and the size relief.

        Never below `minimum`.
        """
        if slack is None:  # the rule is off: no quantile on every frame
            return minimum
        floor = self.floor
        if floor is None:
            return minimum
        recorded = float(np.median(np.fromiter(self._sides, float)))
        relief = self.scale_relief * abs(math.log(max(side, 1.0) / recorded))
        return max(minimum, floor - slack - relief)
