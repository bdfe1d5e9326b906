"""OPE metrics: success (IoU) curve and AUC, precision at 20 px, normalised precision.

Conventions of the OTB / UAV123 toolkits: IoU thresholds 0 to 1 in steps of 0.05 (a frame succeeds
when its IoU is strictly above the threshold), AUC is the mean of that curve; precision is the share of
frames whose centre error is at most 20 px. Normalised precision (LaSOT / TrackingNet) divides the
centre error by the ground-truth size and averages the curve over thresholds 0 to 0.5. Frames without
ground truth (NaN or empty boxes) are left out; frames without tracker output count as failures.
"""
from dataclasses import asdict, dataclass
from typing import Dict, Sequence

import numpy as np

IOU_THRESHOLDS = np.linspace(0.0, 1.0, 21)
PIXEL_THRESHOLDS = np.arange(0, 51, dtype=np.float64)
NORMALISED_THRESHOLDS = np.linspace(0.0, 0.5, 51)


def _as_boxes(boxes) -> np.ndarray:
    out = np.asarray(boxes, dtype=np.float64)
    if out.ndim != 2 or out.shape[1] != 4:
        raise ValueError(f'expected an (N, 4) array of x, y, w, h boxes, got shape {out.shape}')
    return out


def iou(predicted, truth) -> np.ndarray:
    """Per-frame IoU of x, y, w, h boxes; 0 where the prediction is missing (NaN)."""
    p, g = _as_boxes(predicted), _as_boxes(truth)
    x1, y1 = np.maximum(p[:, 0], g[:, 0]), np.maximum(p[:, 1], g[:, 1])
    x2 = np.minimum(p[:, 0] + p[:, 2], g[:, 0] + g[:, 2])
    y2 = np.minimum(p[:, 1] + p[:, 3], g[:, 1] + g[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    union = p[:, 2] * p[:, 3] + g[:, 2] * g[:, 3] - inter
    with np.errstate(invalid='ignore', divide='ignore'):
        out = np.where(union > 0, inter / union, 0.0)
    return np.nan_to_num(out, nan=0.0)


def pair_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Return the IoU of two x, y, w, h boxes (0 when either is empty)."""
    return float(iou([a], [b])[0])


def centre_error(predicted, truth) -> np.ndarray:
    """Per-frame distance (px) between box centres; inf where the prediction is missing."""
    p, g = _as_boxes(predicted), _as_boxes(truth)
    d = (p[:, :2] + p[:, 2:] / 2) - (g[:, :2] + g[:, 2:] / 2)
    return np.nan_to_num(np.hypot(d[:, 0], d[:, 1]), nan=np.inf)


def normalised_centre_error(predicted, truth) -> np.ndarray:
    """Centre error with each axis divided by the ground-truth width / height."""
    p, g = _as_boxes(predicted), _as_boxes(truth)
    d = ((p[:, :2] + p[:, 2:] / 2) - (g[:, :2] + g[:, 2:] / 2)) / g[:, 2:]
    return np.nan_to_num(np.hypot(d[:, 0], d[:, 1]), nan=np.inf)


def valid_truth(truth) -> np.ndarray:
    """Frames whose ground truth is a finite box of positive size."""
    g = _as_boxes(truth)
    return np.isfinite(g).all(axis=1) & (np.nan_to_num(g[:, 2]) > 0) & (np.nan_to_num(g[:, 3]) > 0)


@dataclass(frozen=True)
class OpeResult:
    """The OPE figures and curves of one sequence (or of many frames pooled)."""

    frames: int
    auc: float
    precision_20: float
    normalised_precision: float
    mean_iou: float
    success_curve: tuple
    precision_curve: tuple
    normalised_curve: tuple

    def summary(self) -> Dict[str, float]:
        """Return the scalar figures."""
        return {k: v for k, v in asdict(self).items() if not k.endswith('_curve')}


def evaluate(predicted, truth) -> OpeResult:
    """OPE figures for predicted boxes (NaN rows = no output) against ground truth, frame by frame."""
    p, g = _as_boxes(predicted), _as_boxes(truth)
    if len(p) != len(g):
        raise ValueError(f'{len(p)} predicted boxes for {len(g)} ground-truth boxes')
    keep = valid_truth(g)
    p, g = p[keep], g[keep]
    if not len(g):
        raise ValueError('no frame has a ground-truth box')
    overlaps, errors, normalised = iou(p, g), centre_error(p, g), normalised_centre_error(p, g)
    success = np.array([(overlaps > t).mean() for t in IOU_THRESHOLDS])
    precision = np.array([(errors <= t).mean() for t in PIXEL_THRESHOLDS])
    norm_curve = np.array([(normalised <= t).mean() for t in NORMALISED_THRESHOLDS])
    return OpeResult(frames=int(len(g)), auc=float(success.mean()), precision_20=float((errors <= 20).mean()),
                     normalised_precision=float(norm_curve.mean()), mean_iou=float(overlaps.mean()),
                     success_curve=tuple(success.tolist()), precision_curve=tuple(precision.tolist()),
                     normalised_curve=tuple(norm_curve.tolist()))
