"""A target model learnt online: what tells this target from the look-alikes met around it.

The colour histogram says whether a box has the target's colours; a look-alike recoloured only a little
passes it. A linear discriminant on a small descriptor of the box (mean Lab colour on a 3 x 3 grid of
its centre, and the colours' spread), fitted on the target's trusted boxes against the other peaks of
those frames, learns the direction that separates this target from what has been seen beside it. Until
another peak has been seen it has nothing to say.
"""
from collections import deque
from typing import Deque, Optional, Sequence

import cv2
import numpy as np

from .candidates import inner_bounds

GRID = 3
INNER_MARGIN = 0.15  # of each side, left out: a box's corners are mostly background


def descriptor(image: np.ndarray, box_xywh: Sequence[float]) -> Optional[np.ndarray]:
    """Return the box's layout of colours: Lab means on a 3 x 3 grid and Lab spread (30 values), or None."""
    x1, y1, x2, y2 = inner_bounds(image.shape, box_xywh, INNER_MARGIN)
    if x2 - x1 < GRID or y2 - y1 < GRID:
        return None
    patch = image[y1:y2, x1:x2]
    if max(patch.shape[:2]) > 48:  # the layout needs a few cells, not pixels
        scale = 48.0 / max(patch.shape[:2])
        patch = cv2.resize(patch, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    lab = cv2.cvtColor(np.ascontiguousarray(patch), cv2.COLOR_RGB2LAB).astype(np.float32) / 255.0
    cells = cv2.resize(lab, (GRID, GRID), interpolation=cv2.INTER_AREA).reshape(-1)
    spread = lab.reshape(-1, 3).std(axis=0)
    return np.concatenate([cells, spread]).astype(np.float64)


class TargetModel:
    """Fisher's linear discriminant between the target's recent looks and the other peaks seen."""

    def __init__(self, targets: int = 30, others: int = 30, ridge: float = 1e-3) -> None:
        self.ridge = ridge
        self._targets: Deque[np.ndarray] = deque(maxlen=targets)
        self._others: Deque[np.ndarray] = deque(maxlen=others)
        self._fitted: Optional[tuple] = None

    def reset(self) -> None:
        """Forget everything (a new target)."""
        self._targets.clear()
        self._others.clear()
        self._fitted = None

    def add(self, target: Optional[np.ndarray], others: Sequence[Optional[np.ndarray]] = ()) -> None:
        """Fold in a trusted frame: the target's descriptor and those of the other peaks beside it."""
        if target is not None:
            self._targets.append(target)
        self._others.extend(d for d in others if d is not None)
        self._fitted = None

    @property
    def active(self) -> bool:
        """Whether the model has both sides to tell apart."""
        return bool(self._targets) and bool(self._others)

    def likeness(self, d: Optional[np.ndarray]) -> float:
        """Return where `d` lies between the other peaks (0) and the target (1), clipped to [0, 1].

        1.0 while the model is not active; 0.0 for a box without a descriptor.
        """
        if not self.active:
            return 1.0
        if d is None:
            return 0.0
        w, low, high = self._fit()
        if high - low < 1e-9:
            return 1.0
        return float(np.clip((w @ d - low) / (high - low), 0.0, 1.0))

    def _fit(self) -> tuple:
        if self._fitted is None:
            targets, others = np.asarray(self._targets), np.asarray(self._others)
            mean_t, mean_o = targets.mean(axis=0), others.mean(axis=0)
            scatter = _scatter(targets, mean_t) + _scatter(others, mean_o)
            scatter += self.ridge * np.eye(len(mean_t))
            w = np.linalg.solve(scatter, mean_t - mean_o)
            self._fitted = (w, float(w @ mean_o), float(w @ mean_t))
        return self._fitted


def _scatter(samples: np.ndarray, mean: np.ndarray) -> np.ndarray:
    centred = samples - mean
    return centred.T @ centred / max(len(samples), 1)
