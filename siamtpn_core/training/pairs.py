"""From a frame pair to network inputs: jittered crops, joint augmentation and grid labels."""
import math
from dataclasses import dataclass
from typing import Dict, Optional, Sequence, Tuple

import cv2
import numpy as np
import torch

from ..backends.base import IMAGENET_MEAN, IMAGENET_STD
from ..preprocessing import crop_square, sample_target
from ..models.config import SiamTPNConfig
from .datasets import FramePair
from .teacher import NanoTrackTeacher


@dataclass(frozen=True)
class PairSettings:
    """The official SiamTPN training crops and augmentation."""

    template_factor: float = 1.5
    template_size: int = 80
    search_factor: float = 5.0
    search_size: int = 320
    center_jitter: float = 4.5
    scale_jitter: float = 0.25
    gray_probability: float = 0.05
    flip_probability: float = 0.5
    brightness_jitter: float = 0.2
    blur_probability: float = 0.0   # per crop: see `degrade`
    positive_centerness: float = 0.01
    # A still photograph gives both crops: the template gets its own small shift and scale and
    # its own colour, so the pair differs as two frames of a video would.
    still_template_center_jitter: float = 0.15
    still_template_scale_jitter: float = 0.08
    still_color_jitter: float = 0.15

    @classmethod
    def for_model(cls, model: SiamTPNConfig, **changes: float) -> 'PairSettings':
        """Return the crops `model` takes, the centre jitter scaled with its search context (official: 5.0).

        A search crop of less context keeps the jittered target inside it as often as the official one.
        """
        official = cls()
        return cls(template_factor=model.template_factor, template_size=model.template_size,
                   search_factor=model.search_factor, search_size=model.search_size,
                   center_jitter=official.center_jitter * model.search_factor / official.search_factor,
                   **changes)


def jitter_box(box: np.ndarray, rng: np.random.Generator, center_jitter: float,
               scale_jitter: float) -> np.ndarray:
    """Size × exp(N(0,1)·scale_jitter); centre moved uniformly within ± sqrt(area)·center_jitter / 2."""
    size = box[2:4] * np.exp(rng.standard_normal(2) * scale_jitter)
    max_offset = math.sqrt(float(size[0] * size[1])) * center_jitter
    centre = box[0:2] + 0.5 * box[2:4] + max_offset * (rng.random(2) - 0.5)
    return np.concatenate([centre - 0.5 * size, size])


def crop_pair_frame(image: np.ndarray, crop_box: np.ndarray, target_box: np.ndarray, factor: float,
                    output_size: int) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """Crop as the tracker does (`sample_target`) around `crop_box`; return it and `target_box` in it.

    Training on the crop the tracker makes at run time (same corner rounding, half-pixel resize and
    black last row/column at the image edge) keeps what the network learns equal to what it sees.
    Returns None when the box is too small to crop or the crop holds no image pixel.
    """
    try:
        x1, y1, side = crop_square(crop_box, factor)
    except ValueError:
        return None
    height, width = image.shape[:2]
    if x1 >= width or y1 >= height or x1 + side <= 0 or y1 + side <= 0:
        return None
    crop = sample_target(image, crop_box, factor, output_size)
    scale = crop.resize_factor
    box = np.array([(target_box[0] - x1) * scale, (target_box[1] - y1) * scale,
                    target_box[2] * scale, target_box[3] * scale])
    return crop.patch, box


def degrade(crop: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Blur a crop as a camera or a resize would: Gaussian, motion in a random direction or low resolution.

    Training frames are stored small (targets of at most 40 px), so their crops are upsampled; a sharp
    run-time crop or a blurred fast target must not look foreign to the network.
    """
    kind = rng.integers(3)
    if kind == 0:
        return cv2.GaussianBlur(crop, (0, 0), float(rng.uniform(0.5, 2.0)))
    if kind == 1:
        length = int(rng.integers(3, 10))
        kernel = np.zeros((length, length), np.float32)
        kernel[length // 2, :] = 1.0 / length
        middle = (length - 1) / 2
        rotation = cv2.getRotationMatrix2D((middle, middle), float(rng.uniform(0, 180)), 1)
        kernel = cv2.warpAffine(kernel, rotation, (length, length))
        return cv2.filter2D(crop, -1, kernel / max(float(kernel.sum()), 1e-6))
    side = crop.shape[0]
    small = max(8, int(side * rng.uniform(0.3, 0.7)))
    return cv2.resize(cv2.resize(crop, (small, small), interpolation=cv2.INTER_AREA), (side, side))


def shift_colour(crop: np.ndarray, rng: np.random.Generator, strength: float) -> np.ndarray:
    """Scale each RGB channel by its own factor in [1 - strength, 1 + strength]."""
    gains = rng.uniform(1.0 - strength, 1.0 + strength, 3)
    return np.clip(crop.astype(np.float32) * gains, 0, 255).astype(np.uint8)


def to_tensor(crop: np.ndarray) -> torch.Tensor:
    """uint8 HWC RGB to a normalised CHW float tensor."""
    x = torch.from_numpy(crop).permute(2, 0, 1).float().div_(255.0)
    mean = torch.tensor(IMAGENET_MEAN).view(3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(3, 1, 1)
    return (x - mean) / std


def grid_labels(box_xyxy: np.ndarray, grid: int, positive_centerness: float
                ) -> Tuple[np.ndarray, np.ndarray]:
    """Labels on the grid for a normalised target box.

    Returns `positive` (grid², bool: centerness > threshold) and `inside` (grid², bool: the point
    lies inside the box, where the box is regressed). Centerness is the product over x and y of
    min(d1, d2) / max(d1, d2), the distances from the point to the box's two sides.
    """
    points = (np.arange(grid) + 0.5) / grid
    x1, y1, x2, y2 = box_xyxy

    def axis_centerness(lo: float, hi: float) -> np.ndarray:
        d1, d2 = points - lo, hi - points
        inside = (d1 > 0) & (d2 > 0)
        ratio = np.where(inside, np.minimum(d1, d2) / np.maximum(np.maximum(d1, d2), 1e-12), 0.0)
        return ratio, inside

    cx, in_x = axis_centerness(x1, x2)
    cy, in_y = axis_centerness(y1, y2)
    centerness = np.outer(cy, cx).reshape(-1)
    inside = np.outer(in_y, in_x).reshape(-1)
    return centerness > positive_centerness, inside


class PairProcessor:
    """Makes one training sample from a frame pair, or None when the draw must be rejected.

    With a `teacher`, each sample also carries the teacher's foreground probabilities on the grid
    ('teacher') and whether to learn from them ('distilled': a positive pair whose teacher peak lies
    inside the target box; where the teacher itself is wrong it teaches nothing).
    """

    def __init__(self, settings: PairSettings, grid: int, teacher: Optional[NanoTrackTeacher] = None) -> None:
        self.settings = settings
        self.grid = grid
        self.teacher = teacher

    def __call__(self, pair: FramePair, rng: np.random.Generator) -> Optional[Dict[str, torch.Tensor]]:
        s = self.settings
        template_at = np.asarray(pair.template_box, dtype=np.float64)
        if pair.still:
            template_at = jitter_box(template_at, rng, s.still_template_center_jitter,
                                     s.still_template_scale_jitter)
        template = crop_pair_frame(pair.template_image, template_at, pair.template_box,
                                   s.template_factor, s.template_size)
        jittered = jitter_box(np.asarray(pair.search_box, dtype=np.float64), rng, s.center_jitter,
                              s.scale_jitter)
        search = crop_pair_frame(pair.search_image, jittered, pair.search_box, s.search_factor,
                                 s.search_size)
        if template is None or search is None:
            return None
        (t_crop, _), (s_crop, s_box) = template, search
        teacher_crop = (self.teacher.template_crop(pair.template_image, template_at)
                        if self.teacher and not pair.negative else None)
        if pair.still:
            t_crop = shift_colour(t_crop, rng, s.still_color_jitter)
        t_crop, s_crop, s_box, teacher_crop = self._augment(t_crop, s_crop, s_box, rng, teacher_crop)
        if pair.negative:
            empty = np.zeros(self.grid ** 2, dtype=bool)
            return self._with_teacher(self._sample(t_crop, s_crop, np.zeros(4), empty, empty),
                                      teacher_crop, s_crop)
        box_xyxy = np.clip(np.array([s_box[0], s_box[1], s_box[0] + s_box[2], s_box[1] + s_box[3]])
                           / s.search_size, 0.0, 1.0)
        if box_xyxy[2] - box_xyxy[0] <= 0 or box_xyxy[3] - box_xyxy[1] <= 0:
            return None
        positive, inside = grid_labels(box_xyxy, self.grid, s.positive_centerness)
        return self._with_teacher(self._sample(t_crop, s_crop, box_xyxy, positive, inside),
                                  teacher_crop, s_crop)

    def _with_teacher(self, sample: Dict[str, torch.Tensor], teacher_crop: Optional[np.ndarray],
                      search: np.ndarray) -> Dict[str, torch.Tensor]:
        """Add the teacher's map on the grid and whether it is learnt from.

        A negative (no `teacher_crop`) never teaches, so the teacher does not run for it: its map is zeros.
        """
        if self.teacher is None:
            return sample
        if teacher_crop is None:
            foreground, trusted = np.zeros(self.grid ** 2, np.float32), False
        else:
            foreground = self.teacher.foreground(teacher_crop, search, self.grid)
            trusted = bool(sample['inside'][int(foreground.argmax())])
        sample['teacher'] = torch.from_numpy(foreground)
        sample['distilled'] = torch.tensor(trusted)
        return sample

    @staticmethod
    def _sample(template: np.ndarray, search: np.ndarray, box_xyxy: np.ndarray, positive: np.ndarray,
                inside: np.ndarray) -> Dict[str, torch.Tensor]:
        """Pack a sample (a negative pair has no positive point and no box to regress)."""
        return {'template': to_tensor(template), 'search': to_tensor(search),
                'box': torch.tensor(box_xyxy, dtype=torch.float32),
                'positive': torch.from_numpy(positive), 'inside': torch.from_numpy(inside)}

    def _augment(self, template: np.ndarray, search: np.ndarray, box: np.ndarray, rng: np.random.Generator,
                 teacher_template: Optional[np.ndarray] = None
                 ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """Grey, flip, blur and brightness for the pair; the teacher's template shares all but the blur."""
        s = self.settings
        crops = [template, search] + ([teacher_template] if teacher_template is not None else [])
        if rng.random() < s.gray_probability:
            crops = [cv2.cvtColor(cv2.cvtColor(c, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB) for c in crops]
        if rng.random() < s.flip_probability:
            crops = [np.ascontiguousarray(c[:, ::-1]) for c in crops]
            box = np.array([s.search_size - box[0] - box[2], box[1], box[2], box[3]])
        if s.blur_probability:
            crops[:2] = [degrade(c, rng) if rng.random() < s.blur_probability else c for c in crops[:2]]
        gain = rng.uniform(1.0 - s.brightness_jitter, 1.0 + s.brightness_jitter)
        crops = [cv2.convertScaleAbs(c, alpha=gain) for c in crops]
        return crops[0], crops[1], box, (crops[2] if teacher_template is not None else None)


def collate(samples: Sequence[Dict[str, torch.Tensor]]) -> Dict[str, torch.Tensor]:
    """Stack a list of samples into a batch."""
    return {key: torch.stack([s[key] for s in samples]) for key in samples[0]}
