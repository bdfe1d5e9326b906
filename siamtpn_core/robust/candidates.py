"""Candidate targets in one score map: its distinct peaks, each with its box and appearance.

A Siamese tracker's map often has more than one strong peak when a look-alike is near; keeping the
runners-up lets the tracker choose by motion and appearance instead of by score alone, and remember
the objects it must not hand the track to.
"""
import math
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import cv2
import numpy as np

Box = Tuple[float, float, float, float]
HISTOGRAM_BINS = (12, 4, 4)  # hue, saturation, value
INNER_MARGIN = 0.2  # of each side, left out of the signature


@dataclass(frozen=True)
class Candidate:
    """One peak: its index in the map, raw and windowed score, and the box in image pixels."""

    index: int
    score: float
    ranked: float
    box_xywh: Box


def peak_indices(ranked: np.ndarray, grid: int, count: int, min_ratio: float) -> List[int]:
    """Return the indices of up to `count` local maxima (3 x 3) of a flattened grid x grid map, best first.

    Peaks below `min_ratio` times the best are left out; the best is always first.
    """
    scores = ranked.reshape(grid, grid).astype(np.float32)
    local_max = cv2.dilate(scores, np.ones((3, 3), np.uint8))
    flat = np.flatnonzero((scores >= local_max).reshape(-1))
    best = int(np.argmax(ranked))
    floor = ranked[best] * min_ratio
    others = [int(i) for i in flat[np.argsort(-ranked[flat])] if i != best and ranked[i] >= floor]
    return [best] + others[:count - 1]


def centre_distance(a: Sequence[float], b: Sequence[float]) -> float:
    """Distance in pixels between the centres of two x, y, w, h boxes."""
    return math.hypot(a[0] + a[2] / 2 - b[0] - b[2] / 2, a[1] + a[3] / 2 - b[1] - b[3] / 2)


def inner_bounds(shape: Sequence[int], box_xywh: Sequence[float],
                 margin: float) -> Tuple[int, int, int, int]:
    """Return x1, y1, x2, y2 of a box less `margin` of each side, rounded, clipped to a `shape` frame."""
    height, width = shape[:2]
    x, y, w, h = box_xywh
    x1, y1 = max(0, int(round(x + w * margin))), max(0, int(round(y + h * margin)))
    x2, y2 = min(width, int(round(x + w * (1 - margin)))), min(height, int(round(y + h * (1 - margin))))
    return x1, y1, x2, y2


def appearance(image: np.ndarray, box_xywh: Sequence[float]) -> Optional[np.ndarray]:
    """Colour signature of the image inside a box: a normalised HSV histogram (None if empty)."""
    height, width = image.shape[:2]
    x, y, w, h = box_xywh
    # The central part: a box's corners are mostly background.
    m = INNER_MARGIN
    x, y, w, h = x + w * m, y + h * m, w * (1 - 2 * m), h * (1 - 2 * m)
    x1, y1 = max(0, int(round(x))), max(0, int(round(y)))
    x2, y2 = min(width, int(round(x + w))), min(height, int(round(y + h)))
    if x2 - x1 < 2 or y2 - y1 < 2:
        return None
    patch = image[y1:y2, x1:x2]
    if max(patch.shape[:2]) > 64:  # the signature needs colours, not pixels
        scale = 64.0 / max(patch.shape[:2])
        patch = cv2.resize(patch, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    hsv = cv2.cvtColor(np.ascontiguousarray(patch), cv2.COLOR_RGB2HSV)
    histogram = cv2.calcHist([hsv], [0, 1, 2], None, list(HISTOGRAM_BINS), [0, 180, 0, 256, 0, 256])
    histogram = histogram.reshape(-1)
    return histogram / max(float(histogram.sum()), 1e-9)


def similarity(a: Optional[np.ndarray], b: Optional[np.ndarray]) -> float:
    """Bhattacharyya coefficient of two signatures, in [0, 1] (1: the same colours); 0 if either is None."""
    if a is None or b is None:
        return 0.0
    return float(np.sum(np.sqrt(a * b)))
