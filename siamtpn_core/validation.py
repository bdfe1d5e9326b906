"""Checks of images and boxes handed to the tracker."""
import math
from typing import Sequence, Tuple

import numpy as np

from .errors import InvalidBoxError, InvalidImageError


def check_image(image: object) -> np.ndarray:
    """Return the image if it is a non-empty HxWx3 uint8 array, else raise InvalidImageError."""
    if not isinstance(image, np.ndarray):
        raise InvalidImageError(f'image must be a numpy array, got {type(image).__name__}')
    if image.dtype != np.uint8:
        raise InvalidImageError(f'image must be uint8, got {image.dtype}')
    if image.ndim != 3 or image.shape[2] != 3:
        raise InvalidImageError(f'image must be HxWx3 (RGB), got shape {image.shape}')
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise InvalidImageError(f'image is empty: shape {image.shape}')
    return image


def check_box(box_xywh: Sequence[float], image_hw: Tuple[int, int]) -> Tuple[float, float, float, float]:
    """Return (x, y, w, h) as floats if finite, positive and overlapping the image."""
    try:
        values = tuple(float(v) for v in box_xywh)
    except (TypeError, ValueError):
        raise InvalidBoxError(f'box must be 4 numbers (x, y, w, h), got {box_xywh!r}') from None
    if len(values) != 4:
        raise InvalidBoxError(f'box must be 4 numbers (x, y, w, h), got {len(values)}')
    if not all(math.isfinite(v) for v in values):
        raise InvalidBoxError(f'box is not finite: {values}')
    x, y, w, h = values
    if w <= 0 or h <= 0:
        raise InvalidBoxError(f'box width and height must be positive: {values}')
    height, width = image_hw
    if x >= width or y >= height or x + w <= 0 or y + h <= 0:
        raise InvalidBoxError(f'box {values} lies entirely outside the {width}x{height} image')
    return values
