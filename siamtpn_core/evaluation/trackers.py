"""Trackers under one interface for the OPE harness: SiamTPN and OpenCV's CSRT, KCF, MIL and NanoTrack."""
import os
import time
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
from tqdm import tqdm

Box = Tuple[float, float, float, float]
# NanoTrack v2's release: the backbone, then the neck and head (OpenCV's TrackerNano takes both).
NANOTRACK_FILES = ('nanotrack_backbone_sim.onnx', 'nanotrack_head_sim.onnx')
# OPE from the true first box, then from shifted and scaled ones (spatial robustness): (dx, dy, scale),
# the shifts in fractions of the box's width and height.
STARTS = ((0.0, 0.0, 1.0), (0.1, 0.0, 1.0), (0.0, -0.1, 0.9), (-0.1, 0.1, 1.1))
CONTRIB_HINT = ('needs OpenCV contrib: run scripts/setup_eval_extra.sh (swaps opencv-python-headless for '
                'opencv-contrib-python-headless)')


class TrackerUnavailable(RuntimeError):
    """A peer cannot run here (missing package or model files); the message says what to install."""


class SequenceTracker:
    """init on the first frame, then update per frame; images are RGB uint8, boxes x, y, w, h."""

    name = 'tracker'

    def init(self, image: np.ndarray, box: Box) -> None:
        raise NotImplementedError

    def update(self, image: np.ndarray) -> Optional[Box]:
        raise NotImplementedError


class SiamTPNSequenceTracker(SequenceTracker):
    """siamtpn_core's Tracker (one thread): a box for every frame, as OPE expects."""

    def __init__(self, weights: str, name: str = 'SiamTPN', mode: str = 'official',
                 **settings: object) -> None:
        from ..robust import TRACKER_MODES
        if mode not in TRACKER_MODES:
            raise TrackerUnavailable(f"tracker mode must be one of {', '.join(TRACKER_MODES)}, not {mode!r}")
        self.name = name
        self.tracker = TRACKER_MODES[mode].from_checkpoint(weights, threads=1, **settings)

    def init(self, image: np.ndarray, box: Box) -> None:
        self.tracker.init(image, box)

    def update(self, image: np.ndarray) -> Optional[Box]:
        return self.tracker.track(image).box_xywh


def _opencv_factory(kind: str) -> Callable[[], object]:
    names = {'csrt': 'TrackerCSRT', 'kcf': 'TrackerKCF', 'mil': 'TrackerMIL'}[kind]
    for owner in (cv2, getattr(cv2, 'legacy', None)):
        if owner is None:
            continue
        factory = getattr(owner, f'{names}_create', None)
        factory = factory or getattr(getattr(owner, names, None), 'create', None)
        if factory is not None:
            return factory
    raise TrackerUnavailable(f'{kind.upper()} {CONTRIB_HINT}' if kind != 'mil' else 'OpenCV lacks TrackerMIL')


class OpenCvSequenceTracker(SequenceTracker):
    """OpenCV's classic trackers; they take BGR images and integer boxes."""

    def __init__(self, kind: str, nanotrack_dir: str = '') -> None:
        self.kind = kind
        self.name = {'csrt': 'CSRT', 'kcf': 'KCF', 'mil': 'MIL', 'nanotrack': 'NanoTrack v2'}[kind]
        if kind == 'nanotrack':
            backbone, head = (os.path.join(nanotrack_dir, name) for name in NANOTRACK_FILES)
            if not (os.path.isfile(backbone) and os.path.isfile(head)):
                where = nanotrack_dir or '(no --nanotrack-dir given)'
                raise TrackerUnavailable(f'NanoTrack model files not found in {where}')
            params = cv2.TrackerNano_Params()
            params.backbone, params.neckhead = backbone, head
            self._make = lambda: cv2.TrackerNano_create(params)
        else:
            self._make = _opencv_factory(kind)
        self._tracker = None

    def init(self, image: np.ndarray, box: Box) -> None:
        self._tracker = self._make()
        x, y, w, h = (int(round(v)) for v in box)
        self._tracker.init(cv2.cvtColor(image, cv2.COLOR_RGB2BGR), (x, y, max(1, w), max(1, h)))

    def update(self, image: np.ndarray) -> Optional[Box]:
        ok, box = self._tracker.update(cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
        return tuple(float(v) for v in box) if ok else None


def make_tracker(name: str, weights: str = '', nanotrack_dir: str = '', label: str = '',
                 mode: str = 'official', **settings: object) -> SequenceTracker:
    """Create a tracker by name: siamtpn, csrt, kcf, mil or nanotrack.

    A SiamTPN tracker reports itself as 'SiamTPN (label)' when `label` is given; `settings` go to
    `Tracker.from_checkpoint` (backend, precision, ...).
    """
    cv2.setNumThreads(1)
    if name == 'siamtpn':
        if not weights:
            raise TrackerUnavailable('SiamTPN needs --weights')
        if not os.path.isfile(weights):
            raise TrackerUnavailable(f'SiamTPN weights not found: {weights}')
        return SiamTPNSequenceTracker(weights, f'SiamTPN ({label})' if label else 'SiamTPN', mode,
                                      **settings)
    if name in ('csrt', 'kcf', 'mil', 'nanotrack'):
        return OpenCvSequenceTracker(name, nanotrack_dir)
    raise TrackerUnavailable(f'unknown tracker {name!r}')


def start_box(truth: Sequence[float], shift_x: float, shift_y: float, scale: float) -> Box:
    """Return a perturbed first box around the true one."""
    x, y, w, h = truth
    w2, h2 = w * scale, h * scale
    return x + w / 2 + shift_x * w - w2 / 2, y + h / 2 + shift_y * h - h2 / 2, w2, h2


def first_boxes(truth: Sequence[float], count: int) -> List[Box]:
    """Return the first boxes of `count` OPE starts: the true box, then the perturbed ones of STARTS."""
    return [tuple(truth)] + [start_box(truth, *start) for start in STARTS[1:count]]


def run_sequence(tracker: SequenceTracker, frames: Sequence[np.ndarray], first_box: Box,
                 progress: bool = False) -> Tuple[np.ndarray, List[float]]:
    """Run one pass: init on frame 0 with `first_box`, then update on every later frame.

    Returns the boxes (N, 4; NaN = no output) and the per-frame update times in seconds.
    """
    boxes = np.full((len(frames), 4), np.nan)
    boxes[0] = first_box
    tracker.init(frames[0], first_box)
    times = []
    steps = tqdm(range(1, len(frames)), desc=tracker.name, unit='frame', disable=not progress, leave=False)
    for index in steps:
        start = time.perf_counter()
        box = tracker.update(frames[index])
        times.append(time.perf_counter() - start)
        if box is not None:
            boxes[index] = box
    return boxes, times


def available_trackers(factories: Dict[str, Callable[[], SequenceTracker]]) -> Dict[str, str]:
    """Key -> '' when the tracker can be made, else the reason it cannot."""
    out = {}
    for key, factory in factories.items():
        try:
            factory()
            out[key] = ''
        except (TrackerUnavailable, ValueError) as exc:
            out[key] = str(exc)
    return out
