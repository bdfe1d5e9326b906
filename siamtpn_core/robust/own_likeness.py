"""How closely the target has looked like itself while followed: the bar a box must reach to be it.

A fixed colour threshold lets through a look-alike whose colours are merely close. The target's own
likeness on trusted frames says how close the target itself stays; a clean, steady target stays far
closer than its look-alikes come, a target that changes a lot lowers its own bar.
"""
from collections import deque
from typing import Deque, Optional

import numpy as np


class OwnLikeness:
    """The target's likeness to its remembered look on its last trusted frames."""

    def __init__(self, frames: int = 100, quantile: float = 0.1, min_frames: int = 5) -> None:
        self.quantile = quantile
        self.min_frames = min_frames
        self._history: Deque[float] = deque(maxlen=frames)

    def reset(self) -> None:
        """Forget the history (a new target)."""
        self._history.clear()

    def add(self, likeness: float) -> None:
        """Fold in a trusted frame's likeness."""
        self._history.append(float(likeness))

    @property
    def floor(self) -> Optional[float]:
        """The low quantile of the history: how unlike itself the target has looked; None too early."""
        if len(self._history) < self.min_frames:
            return None
        return float(np.quantile(np.fromiter(self._history, float), self.quantile))

    def bar(self, minimum: float, slack: Optional[float]) -> float:
        """Return the likeness a box needs: the floor less `slack`, never below `minimum`."""
        if slack is None:  # the rule is off: no quantile on every frame
            return minimum
        floor = self.floor
        return minimum if floor is None else max(minimum, floor - slack)
