"""The SiamTPN tracker: inference as the official tracker does it, plus confidence and lost state.

This is `tracker_mode: official`, the paper's tracker number for number; `siamtpn_core.robust` builds
the robust mode on top of its search step.
"""
import enum
import math
from dataclasses import asdict, dataclass, replace
from typing import Optional, Sequence, Tuple

import numpy as np
import torch

from .backends import InferenceBackend, create_backend
from .checkpoint import check_state_dict, load_state_dict
from .errors import NotInitializedError, SiamTPNError
from .models.config import SiamTPNConfig
from .models.siamtpn import SiamTPN
from .preprocessing import sample_target, sample_target_warp
from .validation import check_box, check_image


@dataclass(frozen=True)
class TrackerConfig:
    """Inference settings; the defaults are the official tracker's."""

    template_factor: float = 1.5
    template_size: int = 80
    search_factor: float = 5.0
    search_size: int = 320
    hanning_factor: float = 0.01
    min_side: float = 10.0
    score_threshold: float = 0.3
    lost_after_frames: int = 5
    crop: str = 'official'   # or 'warp': one affine warp, faster, within a grey level of 'official'


class TrackState(enum.Enum):
    """Whether the tracker currently believes it follows the target."""

    IDLE = 'IDLE'
    TRACKING = 'TRACKING'
    UNCERTAIN = 'UNCERTAIN'  # robust mode only: on the target perhaps; a PTZ head should hold
    LOST = 'LOST'


@dataclass(frozen=True)
class TrackResult:
    """One frame's outcome; `box_xywh` is in image pixels, `score` the raw confidence in [0, 1]."""

    box_xywh: Tuple[float, float, float, float]
    score: float
    state: TrackState
    recovered: bool = False


CROPPERS = {'official': sample_target, 'warp': sample_target_warp}


def hanning_window(size: int) -> np.ndarray:
    """Flattened (row-major) outer product of two Hanning windows."""
    w = np.hanning(size)
    return np.outer(w, w).reshape(-1)


def class_scores(cls_logits: np.ndarray) -> np.ndarray:
    """Target probability per point: softmax of the (HW, 2) class logits, second column.

    Computed as the sigmoid of the logit difference (the same function, half the numpy calls: decode
    runs right after the network, on cold caches, where each call costs several microseconds).
    """
    logits = np.asarray(cls_logits, dtype=np.float32)
    # Clipped so that absurd logits saturate to 0 or 1 instead of overflowing exp().
    return 1.0 / (1.0 + np.exp(np.clip(logits[:, 0] - logits[:, 1], -80.0, 80.0)))


def windowed(score: np.ndarray, window: np.ndarray, hanning_factor: float) -> np.ndarray:
    """Return the score map blended with the cosine window, as the official tracker ranks points."""
    return score * (1.0 - hanning_factor) + window * hanning_factor


def box_at(index: int, box_ltrb: np.ndarray, grid: int) -> np.ndarray:
    """Box (x1, y1, x2, y2 in crop units) predicted at one point of the grid x grid map."""
    gy, gx = divmod(index, grid)
    cx, cy = (gx + 0.5) / grid, (gy + 0.5) / grid
    l, t, r, b = box_ltrb[index].tolist()
    return np.array([cx - l, cy - t, cx + r, cy + b], dtype=np.float64)


def decode_best_box(cls_logits: np.ndarray, box_ltrb: np.ndarray, window: np.ndarray,
                    hanning_factor: float) -> Tuple[np.ndarray, float]:
    """Best point of the windowed score map; returns its box (x1,y1,x2,y2 in crop units) and score."""
    score = class_scores(cls_logits)
    best = int(np.argmax(windowed(score, window, hanning_factor)))
    grid = int(round(math.sqrt(score.size)))
    return box_at(best, box_ltrb, grid), float(score[best])


def clip_box(box_xywh: Sequence[float], height: int, width: int, margin: float) -> Tuple[float, ...]:
    """Clip a box to the image, keeping each side at least `margin` pixels, as the official code does."""
    x1, y1, w, h = box_xywh
    x2, y2 = x1 + w, y1 + h
    x1 = min(max(0, x1), width - margin)
    x2 = min(max(margin, x2), width)
    y1 = min(max(0, y1), height - margin)
    y2 = min(max(margin, y2), height)
    return (float(x1), float(y1), float(max(margin, x2 - x1)), float(max(margin, y2 - y1)))


class Tracker:
    """Single-object tracker over an inference backend."""

    def __init__(self, backend: InferenceBackend, config: TrackerConfig = TrackerConfig(),
                 network_config: Optional[SiamTPNConfig] = None) -> None:
        self.backend = backend
        self.config = config
        self.network_config = network_config or SiamTPNConfig()
        if config.crop not in CROPPERS:
            raise SiamTPNError(f"crop must be one of {', '.join(CROPPERS)}, not {config.crop!r}")
        self._crop = CROPPERS[config.crop]
        grid = self.network_config.feature_size(config.search_size)
        self._window = hanning_window(grid)
        self._state: Optional[Tuple[float, float, float, float]] = None
        self._status = TrackState.IDLE
        self._low_frames = 0
        # The raw (class logits, ltrb) maps of the last track(), for inspection and equivalence checks.
        self.head_outputs: Optional[Tuple[np.ndarray, np.ndarray]] = None

    @classmethod
    def from_checkpoint(cls, path: str, backend: str = 'torch', threads: Optional[int] = 1,
                        precision: str = 'fp32', **settings: object) -> 'Tracker':
        """Load an official, bare or project checkpoint; `settings` override TrackerConfig fields.

        Crop sizes default to the ones the checkpoint's network was built for.
        """
        return cls(*load_parts(path, backend, threads, precision, settings))

    @property
    def state(self) -> TrackState:
        """IDLE before init, TRACKING while confident, LOST after `lost_after_frames` weak frames."""
        return self._status

    @property
    def box_xywh(self) -> Optional[Tuple[float, float, float, float]]:
        """The current estimate, or None before init."""
        return self._state

    def init(self, image: np.ndarray, box_xywh: Sequence[float]) -> None:
        """Take the template from `image` around `box_xywh`; replaces any previous target."""
        image = check_image(image)
        box = check_box(box_xywh, image.shape[:2])
        c = self.config
        crop = self._crop(image, box, c.template_factor, c.template_size)
        self.backend.set_template(crop.patch)
        self._state = box
        self._status = TrackState.TRACKING
        self._low_frames = 0

    def rescale(self, scale_x: float, scale_y: float) -> None:
        """Follow a change of image resolution: the current box is scaled, the template stays."""
        if self._state is not None:
            x, y, w, h = self._state
            self._state = (x * scale_x, y * scale_y, w * scale_x, h * scale_y)

    def reset(self) -> None:
        """Forget the target."""
        self._state = None
        self._status = TrackState.IDLE
        self._low_frames = 0

    def track(self, image: np.ndarray, prior_xywh: Optional[Sequence[float]] = None) -> TrackResult:
        """Locate the target in `image`, searching around `prior_xywh` or the last estimate."""
        if self._state is None:
            raise NotInitializedError('track() called before init()')
        image = check_image(image)
        height, width = image.shape[:2]
        prior = self._state if prior_xywh is None else check_box(prior_xywh, (height, width))
        c = self.config
        crop, (cls_logits, box_ltrb) = self._search(image, prior)
        box, score = decode_best_box(cls_logits, box_ltrb, self._window, c.hanning_factor)
        box_xywh = self._map_back(box, crop.resize_factor, prior)
        self._state = clip_box(box_xywh, height, width, c.min_side)
        recovered = self._update_status(score)
        return TrackResult(self._state, score, self._status, recovered)

    def _search(self, image: np.ndarray, prior: Sequence[float]):
        """Crop the search region around `prior` and run the network; returns (crop, head outputs)."""
        c = self.config
        crop = self._crop(image, prior, c.search_factor, c.search_size)
        self.head_outputs = self.backend.search(crop.patch)
        return crop, self.head_outputs

    def _map_back(self, box_xyxy: np.ndarray, resize_factor: float,
                  prior: Sequence[float]) -> Tuple[float, float, float, float]:
        scale = self.config.search_size / resize_factor
        x1, y1, x2, y2 = (float(v) * scale for v in box_xyxy)
        cx, cy, w, h = (x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1
        half = 0.5 * scale
        cx_real = cx + (prior[0] + 0.5 * prior[2] - half)
        cy_real = cy + (prior[1] + 0.5 * prior[3] - half)
        return (cx_real - 0.5 * w, cy_real - 0.5 * h, w, h)

    def _update_status(self, score: float) -> bool:
        if score >= self.config.score_threshold:
            recovered = self._status is TrackState.LOST
            self._low_frames = 0
            self._status = TrackState.TRACKING
            return recovered
        self._low_frames += 1
        if self._low_frames >= self.config.lost_after_frames:
            self._status = TrackState.LOST
        return False

    def settings(self) -> dict:
        """Return the inference settings in force, for logs and timing messages."""
        return {**asdict(self.config), 'backend': self.backend.name, 'precision': self.backend.precision}


def load_parts(path: str, backend: str, threads: Optional[int], precision: str,
               settings: dict) -> Tuple[InferenceBackend, TrackerConfig, SiamTPNConfig]:
    """Backend, tracker settings and network settings of a checkpoint, as a Tracker takes them."""
    if threads is not None:
        torch.set_num_threads(int(threads))
    model = load_model(path)
    crops = {name: getattr(model.config, name)
             for name in ('search_size', 'template_size', 'search_factor', 'template_factor')}
    config = replace(TrackerConfig(), **{**crops, **settings})
    engine = create_backend(backend, model, precision, config.template_size, config.search_size,
                            int(threads or torch.get_num_threads()))
    return engine, config, model.config


def load_model(path: str) -> SiamTPN:
    """Build the network described by a checkpoint and load its weights with strict checks."""
    state, recorded = load_state_dict(path)
    config = SiamTPNConfig.from_record(recorded)
    model = SiamTPN(config)
    check_state_dict(model, state, path)
    model.load_state_dict(state)
    return model.eval()


__all__ = ['Tracker', 'TrackerConfig', 'TrackResult', 'TrackState', 'load_model']
