"""Procedural imagery: textures, target sprites and whole tracking sequences, deterministic per seed.

Used as an endless training source and as the scene of the PTZ camera simulator, so nothing has to be
downloaded to train, test or demonstrate the tracker.
"""
import math
import pathlib
from dataclasses import dataclass
from typing import List, Optional, Tuple

import cv2
import numpy as np

from .sequences import write_sequence


def noise_field(rng: np.random.Generator, height: int, width: int, octaves: int = 3) -> np.ndarray:
    """Smooth multi-scale value noise in [0, 1], float32 HxW."""
    field = np.zeros((height, width), np.float32)
    weight_sum = 0.0
    for octave in range(octaves):
        cells = 2 ** (octave + 1)
        coarse = rng.random((cells + 1, cells + 1), dtype=np.float32)
        weight = 0.5 ** octave
        field += weight * cv2.resize(coarse, (width, height), interpolation=cv2.INTER_LINEAR)
        weight_sum += weight
    field /= weight_sum
    lo, hi = float(field.min()), float(field.max())
    return (field - lo) / max(hi - lo, 1e-6)


def _colour(rng: np.random.Generator) -> Tuple[int, int, int]:
    return tuple(int(c) for c in rng.integers(0, 256, 3))


def random_texture(rng: np.random.Generator, height: int, width: int, shapes: int = 24,
                   shape_scale: int = 0) -> np.ndarray:
    """Make an RGB uint8 texture: coloured noise with scattered rectangles, discs and lines.

    Shapes are up to `shape_scale` pixels (default: an eighth of the larger side).
    """
    palette = rng.integers(0, 256, (3, 3)).astype(np.float32)
    ramp = np.linspace(0.0, 2.0, 256, dtype=np.float32)[:, None]
    lut = np.where(ramp < 1.0, palette[0] + (palette[1] - palette[0]) * ramp,
                   palette[1] + (palette[2] - palette[1]) * (ramp - 1.0)).astype(np.uint8)
    levels = (noise_field(rng, height, width) * 255).astype(np.uint8)
    image = np.ascontiguousarray(lut[levels])
    scale = shape_scale * 8 if shape_scale else max(height, width)
    for _ in range(shapes):
        kind = rng.integers(0, 3)
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        size = int(rng.integers(2, max(3, scale // 8)))
        if kind == 0:
            cv2.rectangle(image, (x, y), (x + size, y + int(rng.integers(2, size + 2))), _colour(rng), -1)
        elif kind == 1:
            cv2.circle(image, (x, y), size // 2 + 1, _colour(rng), -1, cv2.LINE_AA)
        else:
            end = (x + int(rng.integers(-size, size + 1)), y + int(rng.integers(-size, size + 1)))
            cv2.line(image, (x, y), end, _colour(rng), int(rng.integers(1, 4)), cv2.LINE_AA)
    return image


def _shape_mask(rng: np.random.Generator, size: int) -> np.ndarray:
    mask = np.zeros((size, size), np.uint8)
    c = size / 2.0
    kind = rng.integers(0, 3)
    if kind == 0:
        axes = (int(c * rng.uniform(0.55, 0.98)), int(c * rng.uniform(0.55, 0.98)))
        cv2.ellipse(mask, (int(c), int(c)), axes, 0, 0, 360, 255, -1, cv2.LINE_AA)
    elif kind == 1:
        half = c * rng.uniform(0.55, 0.98, 2)
        cv2.rectangle(mask, (int(c - half[0]), int(c - half[1])), (int(c + half[0]), int(c + half[1])),
                      255, -1)
    else:
        corners = int(rng.integers(5, 9))
        angles = np.sort(rng.uniform(0, 2 * math.pi, corners))
        radii = c * rng.uniform(0.6, 0.98, corners)
        points = np.stack([c + radii * np.cos(angles), c + radii * np.sin(angles)], 1).astype(np.int32)
        cv2.fillPoly(mask, [points], 255, cv2.LINE_AA)
    return mask


@dataclass(frozen=True)
class Sprite:
    """A textured object: RGB pixels and an alpha mask in [0, 1] of the same square size."""

    rgb: np.ndarray
    alpha: np.ndarray

    def recoloured(self, rng: np.random.Generator, strength: float) -> 'Sprite':
        """Return a look-alike: the same shape and pattern with shifted colours."""
        shift = rng.uniform(-strength, strength, 3) * 255
        return Sprite(np.clip(self.rgb.astype(np.float32) + shift, 0, 255).astype(np.uint8), self.alpha)


def random_sprite(rng: np.random.Generator, size: int = 96) -> Sprite:
    """Make a target-like object: a random shape filled with a bold pattern over its own texture."""
    rgb = random_texture(rng, size, size, shapes=8)
    pattern = rng.integers(0, 3)
    yy, xx = np.mgrid[0:size, 0:size]
    period = rng.uniform(6, 20)
    if pattern == 0:
        stripes = (np.sin((xx * math.cos(period) + yy * math.sin(period)) / period * 2 * math.pi) > 0)
    elif pattern == 1:
        stripes = ((xx // int(period)) + (yy // int(period))) % 2 == 0
    else:
        stripes = np.hypot(xx - size / 2, yy - size / 2) % period < period / 2
    rgb[stripes] = (0.5 * rgb[stripes] + 0.5 * np.array(_colour(rng))).astype(np.uint8)
    mask = _shape_mask(rng, size)
    outline = cv2.morphologyEx(mask, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8))
    rgb[outline > 0] = (rgb[outline > 0] * 0.4).astype(np.uint8)
    return Sprite(rgb, mask.astype(np.float32) / 255.0)


def paste_sprite(frame: np.ndarray, sprite: Sprite, centre: Tuple[float, float], side: float,
                 angle_deg: float = 0.0) -> Optional[Tuple[float, float, float, float]]:
    """Alpha-blend `sprite` scaled to `side` px and rotated about `centre` into `frame` (in place).

    Returns the object's full bounding box (x, y, w, h) in frame pixels, or None when nothing of it
    lands inside the frame.
    """
    size = sprite.rgb.shape[0]
    scale = side / size
    matrix = cv2.getRotationMatrix2D((size / 2.0, size / 2.0), angle_deg, scale)
    matrix[:, 2] += np.array(centre) - size / 2.0
    ys, xs = np.nonzero(sprite.alpha > 0.5)
    corners = np.stack([xs, ys, np.ones_like(xs)], 0).astype(np.float64)
    mapped = matrix @ corners
    x1, y1 = mapped.min(axis=1)
    x2, y2 = mapped.max(axis=1) + scale
    box = (float(x1), float(y1), float(x2 - x1), float(y2 - y1))
    height, width = frame.shape[:2]
    rx1, ry1 = max(0, int(math.floor(x1)) - 1), max(0, int(math.floor(y1)) - 1)
    rx2, ry2 = min(width, int(math.ceil(x2)) + 1), min(height, int(math.ceil(y2)) + 1)
    if rx2 <= rx1 or ry2 <= ry1:
        return None
    local = matrix.copy()
    local[:, 2] -= (rx1, ry1)
    roi_size = (rx2 - rx1, ry2 - ry1)
    rgb = cv2.warpAffine(sprite.rgb, local, roi_size, flags=cv2.INTER_LINEAR)
    alpha = cv2.warpAffine(sprite.alpha, local, roi_size, flags=cv2.INTER_LINEAR)[..., None]
    roi = frame[ry1:ry2, rx1:rx2]
    roi[:] = (roi * (1.0 - alpha) + rgb * alpha).astype(np.uint8)
    return box


class SmoothPath:
    """A smooth, bounded 1-D signal: a sum of sinusoids with random frequencies and phases."""

    def __init__(self, rng: np.random.Generator, amplitude: float, period_frames: float,
                 components: int = 3) -> None:
        self.amplitudes = amplitude * rng.dirichlet(np.ones(components))
        self.frequencies = 2 * math.pi / (period_frames * rng.uniform(0.5, 2.0, components))
        self.phases = rng.uniform(0, 2 * math.pi, components)

    def __call__(self, t: float) -> float:
        return float(np.sum(self.amplitudes * np.sin(self.frequencies * t + self.phases)))


@dataclass
class _Mover:
    sprite: Sprite
    x: SmoothPath
    y: SmoothPath
    log_scale: SmoothPath
    angle: SmoothPath
    base: Tuple[float, float, float]  # centre x, centre y, side

    def pose(self, t: float) -> Tuple[Tuple[float, float], float, float]:
        cx, cy, side = self.base
        return (cx + self.x(t), cy + self.y(t)), side * math.exp(self.log_scale(t)), self.angle(t)


@dataclass(frozen=True)
class SyntheticFrame:
    """One rendered frame: RGB uint8 image, the target's box (x, y, w, h) and whether it is visible."""

    image: np.ndarray
    box_xywh: np.ndarray
    visible: bool


class ProceduralSequence:
    """A tracking sequence made on the fly.

    A textured target moves over a drifting textured background, with scale change, rotation,
    look-alike distractors, an occluder, blur and illumination change.

    Any frame can be rendered directly from its index; the same seed always gives the same frames.
    """

    def __init__(self, seed: int, length: int = 300, size: Tuple[int, int] = (360, 480)) -> None:
        rng = np.random.default_rng(seed)
        self.length = length
        self.height, self.width = size
        margin = 96
        self._background = random_texture(rng, self.height + 2 * margin, self.width + 2 * margin, 60)
        self._margin = margin
        self._drift = (SmoothPath(rng, margin * 0.9, 300), SmoothPath(rng, margin * 0.9, 300))
        short = min(self.height, self.width)
        side = short * rng.uniform(0.08, 0.35)
        target_sprite = random_sprite(rng)
        self._target = self._mover(rng, target_sprite, side)
        self._distractors: List[_Mover] = []
        for _ in range(int(rng.integers(0, 4))):
            sprite = target_sprite.recoloured(rng, 0.25) if rng.random() < 0.6 else random_sprite(rng)
            self._distractors.append(self._mover(rng, sprite, side * rng.uniform(0.7, 1.3)))
        self._occluder = self._mover(rng, random_sprite(rng), side * 1.2) if rng.random() < 0.4 else None
        self._light = SmoothPath(rng, rng.uniform(0.0, 0.35), 150)
        self._blur = SmoothPath(rng, rng.uniform(0.0, 2.5), 80)
        noise_sigma = float(rng.uniform(0, 6))
        tile = np.clip(rng.normal(128, noise_sigma, (128, 128, 3)), 0, 255).astype(np.uint8)
        reps = ((self.height + 64) // 128 + 1, (self.width + 64) // 128 + 1, 1)
        self._noise = np.tile(tile, reps)

    def _mover(self, rng: np.random.Generator, sprite: Sprite, side: float) -> _Mover:
        base = (self.width * rng.uniform(0.3, 0.7), self.height * rng.uniform(0.3, 0.7), side)
        speed = rng.uniform(0.3, 1.0)
        return _Mover(sprite, SmoothPath(rng, self.width * 0.35, 200 / speed),
                      SmoothPath(rng, self.height * 0.35, 200 / speed),
                      SmoothPath(rng, rng.uniform(0.0, 0.5), 150), SmoothPath(rng, rng.uniform(0, 40), 200),
                      base)

    def __len__(self) -> int:
        return self.length

    def write(self, folder: str, suffix: str = '.png') -> pathlib.Path:
        """Render every frame into an OTB-style folder (img/, groundtruth.txt)."""
        frames = [self.frame(i) for i in range(self.length)]
        return write_sequence(folder, (f.image for f in frames),
                              [tuple(f.box_xywh) if f.visible else None for f in frames], suffix)

    def frame(self, index: int) -> SyntheticFrame:
        """Render frame `index` (0-based)."""
        t = float(index)
        frame = self._render_background(t)
        for mover in self._distractors:
            centre, side, angle = mover.pose(t)
            paste_sprite(frame, mover.sprite, centre, side, angle)
        centre, side, angle = self._target.pose(t)
        box = paste_sprite(frame, self._target.sprite, centre, side, angle)
        occluded = 0.0
        if self._occluder is not None and box is not None:
            o_centre, o_side, o_angle = self._occluder.pose(t)
            o_box = paste_sprite(frame, self._occluder.sprite, o_centre, o_side, o_angle)
            occluded = _overlap_fraction(box, o_box) if o_box is not None else 0.0
        frame = self._photometric(frame, t, index)
        return self._labelled(frame, box, occluded)

    def _render_background(self, t: float) -> np.ndarray:
        m = self._margin
        dx, dy = self._drift[0](t), self._drift[1](t)
        matrix = np.float32([[1, 0, -(m + dx)], [0, 1, -(m + dy)]])
        return cv2.warpAffine(self._background, matrix, (self.width, self.height),
                              flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)

    def _photometric(self, frame: np.ndarray, t: float, index: int) -> np.ndarray:
        sigma = abs(self._blur(t))
        if sigma > 0.6:
            frame = cv2.GaussianBlur(frame, (0, 0), sigma)
        gain = max(0.2, 1.0 + self._light(t))
        # Sensor noise: a per-sequence noise tile, shifted per frame (cheap and deterministic).
        dy, dx = (index * 7) % 64, (index * 13) % 64
        noise = self._noise[dy:dy + self.height, dx:dx + self.width]
        return cv2.addWeighted(frame, gain, noise, 1.0, -128.0)

    def _labelled(self, frame: np.ndarray, box: Optional[Tuple[float, ...]],
                  occluded: float) -> SyntheticFrame:
        if box is None:
            return SyntheticFrame(frame, np.full(4, np.nan), False)
        part, inside = clip_to_frame(box, self.width, self.height)
        visible = inside > 0.5 and occluded < 0.5
        clipped = np.array(part)
        return SyntheticFrame(frame, clipped, bool(visible and clipped[2] >= 4 and clipped[3] >= 4))


def clip_to_frame(box: Tuple[float, ...], width: int, height: int
                  ) -> Tuple[Tuple[float, float, float, float], float]:
    """Clip an x, y, w, h box to the frame; returns the part inside and the share of its area kept."""
    x, y, w, h = box
    x1, y1 = max(0.0, x), max(0.0, y)
    part_w = max(0.0, min(float(width), x + w) - x1)
    part_h = max(0.0, min(float(height), y + h) - y1)
    return (x1, y1, part_w, part_h), part_w * part_h / max(w * h, 1e-6)


def _overlap_fraction(box: Tuple[float, ...], cover: Tuple[float, ...]) -> float:
    """Share of `box` covered by `cover` (both x, y, w, h)."""
    ix = max(0.0, min(box[0] + box[2], cover[0] + cover[2]) - max(box[0], cover[0]))
    iy = max(0.0, min(box[1] + box[3], cover[1] + cover[3]) - max(box[1], cover[1]))
    return ix * iy / max(box[2] * box[3], 1e-6)
