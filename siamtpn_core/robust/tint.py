"""A box's mean chroma, and how close it is to the target's: what a recoloured look-alike cannot match.

The colour histogram is coarse (12 x 4 x 4 bins): an object whose colours are all shifted by a few
tens of levels mostly stays in the same bins and looks like the target. Its mean colour moves by the
whole shift. The target's own mean stays close to itself while it is followed, so a box whose mean lies
further from the target's than the target has strayed from itself is not the target.

Only the chroma counts (Lab's a* and b*): real light, shade and exposure move a target's lightness far
more than its hue, and the full Lab mean cost real sequences 0.05 AUC that the chroma does not.
"""
from typing import Optional, Sequence

import cv2
import numpy as np

from .candidates import inner_bounds

INNER_MARGIN = 0.2  # of each side, left out: a box's corners are mostly background
SCALE = 20.0  # chroma units (of 255) at which the likeness falls to 1/e


def mean_colour(image: np.ndarray, box_xywh: Sequence[float]) -> Optional[np.ndarray]:
    """Return the mean chroma (Lab a*, b* in 0-255 units) of the inner part of a box; None if empty."""
    x1, y1, x2, y2 = inner_bounds(image.shape, box_xywh, INNER_MARGIN)
    if x2 - x1 < 2 or y2 - y1 < 2:
        return None
    step = max(1, max(x2 - x1, y2 - y1) // 32)  # the mean needs a sample, not every pixel
    patch = np.ascontiguousarray(image[y1:y2:step, x1:x2:step])
    lab = cv2.cvtColor(patch, cv2.COLOR_RGB2LAB)
    return np.array(cv2.mean(lab)[1:3])  # cv2.mean: 3 us where numpy's mean over an axis takes 95


def tint_likeness(reference: Optional[np.ndarray], colour: Optional[np.ndarray]) -> float:
    """exp(-distance / SCALE) between two mean colours, in (0, 1] (1: the same); 0 if either is None."""
    if reference is None or colour is None:
        return 0.0
    return float(np.exp(-np.linalg.norm(reference - colour) / SCALE))
