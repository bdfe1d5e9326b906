"""A teacher's score maps for distillation: NanoTrack v2 (ONNX) run on the training pair's own crops.

The teacher sees the student's search crop (resized to its 255 px input) and its own template crop
(127 px, NanoTrack's context), so its foreground probabilities fall on the same image region as the
student's grid and are resampled onto it. It runs through OpenCV's dnn module, as OpenCV's TrackerNano
does: the ONNX backbone has a fixed 255 px input that only OpenCV reshapes to the template's 127 px.
"""
import math
import os
from typing import Sequence, Tuple

import cv2
import numpy as np

from ..evaluation.trackers import NANOTRACK_FILES
from ..preprocessing import sample_target

TEMPLATE_SIZE = 127
SEARCH_SIZE = 255
STRIDE = 16


class TeacherError(RuntimeError):
    """The teacher's files are missing or cannot be loaded."""


def nanotrack_context(box_xywh: Sequence[float]) -> float:
    """Return NanoTrack's template side over sqrt(w·h): sqrt((w + p)(h + p)), p = (w + h) / 2."""
    _, _, w, h = box_xywh
    pad = 0.5 * (w + h)
    return math.sqrt((w + pad) * (h + pad) / (w * h))


def resample_indices(grid: int, teacher_grid: int) -> np.ndarray:
    """Fractional teacher-map indices of the student's grid points (one axis).

    Student point j lies at (j + 0.5) / grid of its crop, (j + 0.5)·255 / grid px once resized to the
    teacher's input; NanoTrack's cell i lies at STRIDE·(i - teacher_grid // 2) px from that crop's centre.
    """
    pixels = (np.arange(grid) + 0.5) * SEARCH_SIZE / grid
    return teacher_grid // 2 + (pixels - (SEARCH_SIZE - 1) / 2) / STRIDE


def _bilinear_weights(indices: np.ndarray, size: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    clamped = np.clip(indices, 0, size - 1)
    low = np.minimum(np.floor(clamped).astype(int), size - 2)
    return low, low + 1, clamped - low


class NanoTrackTeacher:
    """Foreground probability of NanoTrack v2 at the student's grid points, for one pair at a time."""

    def __init__(self, directory: str) -> None:
        paths = [os.path.join(directory, name) for name in NANOTRACK_FILES]
        missing = [p for p in paths if not os.path.isfile(p)]
        if missing:
            raise TeacherError(f'teacher files missing: {", ".join(missing)}')
        try:
            self._backbone, self._head = (cv2.dnn.readNet(p) for p in paths)
        except cv2.error as exc:
            raise TeacherError(f'cannot load the teacher from {directory}: {exc}') from exc
        self.directory = directory

    def template_crop(self, image: np.ndarray, box_xywh: Sequence[float]) -> np.ndarray:
        """Crop the teacher's 127 px template (RGB) around `box_xywh`."""
        return sample_target(image, box_xywh, nanotrack_context(box_xywh), TEMPLATE_SIZE).patch

    def foreground(self, template_rgb: np.ndarray, search_rgb: np.ndarray, grid: int) -> np.ndarray:
        """(grid²,) float32 teacher foreground probabilities at the student's grid points, row-major."""
        search = cv2.resize(search_rgb, (SEARCH_SIZE, SEARCH_SIZE), interpolation=cv2.INTER_LINEAR)
        kernel = self._features(template_rgb)
        features = self._features(search)
        self._head.setInput(kernel, 'input1')
        self._head.setInput(features, 'input2')
        logits = self._head.forward('output1')[0]
        probability = _softmax_foreground(logits)
        return self._resample(probability, grid)

    def _features(self, crop_rgb: np.ndarray) -> np.ndarray:
        # NanoTrack was trained on OpenCV's BGR frames, 0-255, no normalisation.
        blob = np.ascontiguousarray(crop_rgb[:, :, ::-1].transpose(2, 0, 1)[None], dtype=np.float32)
        self._backbone.setInput(blob)
        return self._backbone.forward().copy()

    @staticmethod
    def _resample(probability: np.ndarray, grid: int) -> np.ndarray:
        size = probability.shape[0]
        low, high, frac = _bilinear_weights(resample_indices(grid, size), size)
        rows = probability[low] * (1 - frac)[:, None] + probability[high] * frac[:, None]
        table = rows[:, low] * (1 - frac)[None, :] + rows[:, high] * frac[None, :]
        return table.reshape(-1).astype(np.float32)


def _softmax_foreground(logits: np.ndarray) -> np.ndarray:
    """(2, H, W) logits → (H, W) probability of channel 1 (NanoTrack's foreground)."""
    shifted = logits - logits.max(axis=0, keepdims=True)
    exp = np.exp(shifted)
    return exp[1] / exp.sum(axis=0)
