"""Crops around the target, reproducing the official tracker's sampling exactly."""
import math
from dataclasses import dataclass
from typing import Sequence, Tuple

import cv2
import numpy as np


@dataclass(frozen=True)
class Crop:
    """A square patch resized to `output_size`; `resize_factor` = output_size / crop side in pixels."""

    patch: np.ndarray
    resize_factor: float


def crop_side(box_xywh: Sequence[float], factor: float) -> int:
    """Side of the square crop: ceil(sqrt(w*h) * factor)."""
    _, _, w, h = box_xywh
    return int(math.ceil(math.sqrt(w * h) * factor))


def crop_square(box_xywh: Sequence[float], factor: float) -> Tuple[int, int, int]:
    """Top-left corner and side (x1, y1, side) of the square crop centred on the box."""
    x, y, w, h = box_xywh
    side = crop_side(box_xywh, factor)
    if side < 1:
        raise ValueError('box too small to crop')
    return round(x + 0.5 * w - side * 0.5), round(y + 0.5 * h - side * 0.5), side


def sample_target(image: np.ndarray, box_xywh: Sequence[float], factor: float, output_size: int) -> Crop:
    """Square crop centred on the box, zero padded outside the image, bilinear resized.

    Like the official code, the right/bottom padding is one pixel too wide (`x2 - W + 1`), so the
    image's last column/row becomes zeros whenever the crop reaches it.
    """
    x1, y1, side = crop_square(box_xywh, factor)
    x2, y2 = x1 + side, y1 + side
    height, width = image.shape[:2]
    left, top = max(0, -x1), max(0, -y1)
    right, bottom = max(x2 - width + 1, 0), max(y2 - height + 1, 0)
    inner = image[y1 + top:y2 - bottom, x1 + left:x2 - right]
    if inner.size == 0:
        patch = np.zeros((output_size, output_size, image.shape[2]), dtype=image.dtype)
    elif left == top == right == bottom == 0:  # inside the image: resize the view, no padded copy
        patch = cv2.resize(inner, (output_size, output_size))
    else:
        padded = cv2.copyMakeBorder(inner, top, bottom, left, right, cv2.BORDER_CONSTANT, value=0)
        patch = cv2.resize(padded, (output_size, output_size))
    return Crop(patch, output_size / side)


def sample_target_warp(image: np.ndarray, box_xywh: Sequence[float], factor: float, output_size: int) -> Crop:
    """Crop as `sample_target` does, in one affine warp (no slice, pad and resize copies).

    Keeps the official edge quirk (the last column/row is black whenever the crop reaches it) by
    warping from a view without it. Interpolation weights differ slightly from cv2.resize (OpenCV's
    warp uses 5-bit weights), so pixels may differ by a grey level: close, not bit-identical.
    """
    x1, y1, side = crop_square(box_xywh, factor)
    height, width = image.shape[:2]
    rows = height - 1 if y1 + side >= height else height
    columns = width - 1 if x1 + side >= width else width
    source = image[:rows, :columns]
    scale = side / output_size
    # Destination pixel u samples source x = scale * (u + 0.5) - 0.5 + x1, as cv2.resize does.
    matrix = np.array([[scale, 0.0, x1 + 0.5 * scale - 0.5], [0.0, scale, y1 + 0.5 * scale - 0.5]])
    patch = cv2.warpAffine(source, matrix, (output_size, output_size),
                           flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT,
                           borderValue=0)
    return Crop(patch, output_size / side)
