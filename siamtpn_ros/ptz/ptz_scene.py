"""A virtual pan-tilt-zoom camera looking at a procedural world (no ROS here).

World frame (REP 103): x forward, y left, z up. A direction has an azimuth (positive to the left)
and an elevation (positive up). The head's pan is the azimuth it looks at (positive turns left), its
tilt the depression below the horizon (positive turns down), its zoom the focal length over the
widest one. The background is an equirectangular 360-degree panorama; the target and its
look-alikes are sprites at world directions, drawn at their projected size so they stay sharp at
every zoom. Everything is deterministic given the seed.
"""
import math
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

import cv2
import numpy as np

from siamtpn_core.robust.ego_motion import camera_axes, direction
from siamtpn_core.synthetic import (clip_to_frame, paste_sprite, random_sprite, random_texture, SmoothPath,
                                    Sprite)


@dataclass(frozen=True)
class HeadLimits:
    """Mechanical limits and response of the head."""

    max_pan_rate: float = 1.5        # rad/s
    max_tilt_rate: float = 1.0       # rad/s
    tilt_range: Tuple[float, float] = (-0.5, 0.9)   # rad, positive down
    zoom_range: Tuple[float, float] = (1.0, 4.0)
    max_zoom_rate: float = 0.8       # d ln(zoom) / dt, 1/s
    lag_s: float = 0.08              # first-order time constant of the rate response
    command_timeout_s: float = 0.5   # a driver stops the head when commands stop


@dataclass
class HeadState:
    """Pose and rates of the head."""

    pan: float = 0.0
    tilt: float = 0.0
    zoom: float = 1.0
    pan_rate: float = 0.0
    tilt_rate: float = 0.0
    zoom_rate: float = 0.0


class PtzHead:
    """Velocity-commanded head: rates follow commands through a first-order lag, clamped to limits."""

    def __init__(self, limits: HeadLimits = HeadLimits(), state: Optional[HeadState] = None) -> None:
        self.limits = limits
        self.state = state or HeadState()
        self.command = (0.0, 0.0, 0.0)
        self.command_age = math.inf

    def set_command(self, pan_rate: float, tilt_rate: float, zoom_rate: float) -> None:
        """Take a new velocity command (rad/s, rad/s, 1/s); non-finite values count as zero."""
        values = [v if math.isfinite(v) else 0.0 for v in (pan_rate, tilt_rate, zoom_rate)]
        self.command = tuple(values)
        self.command_age = 0.0

    def step(self, dt: float) -> None:
        """Advance the head by `dt` seconds."""
        lim, s = self.limits, self.state
        self.command_age += dt
        target = self.command if self.command_age <= lim.command_timeout_s else (0.0, 0.0, 0.0)
        target = (_clamp(target[0], lim.max_pan_rate), _clamp(target[1], lim.max_tilt_rate),
                  _clamp(target[2], lim.max_zoom_rate))
        alpha = 1.0 - math.exp(-dt / lim.lag_s) if lim.lag_s > 0 else 1.0
        s.pan_rate += alpha * (target[0] - s.pan_rate)
        s.tilt_rate += alpha * (target[1] - s.tilt_rate)
        s.zoom_rate += alpha * (target[2] - s.zoom_rate)
        s.pan = math.remainder(s.pan + s.pan_rate * dt, 2 * math.pi)
        tilt = s.tilt + s.tilt_rate * dt
        s.tilt = min(max(tilt, lim.tilt_range[0]), lim.tilt_range[1])
        if s.tilt != tilt:
            s.tilt_rate = 0.0
        zoom = s.zoom * math.exp(s.zoom_rate * dt)
        s.zoom = min(max(zoom, lim.zoom_range[0]), lim.zoom_range[1])
        if s.zoom != zoom:
            s.zoom_rate = 0.0


def _clamp(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera: image size and horizontal field of view at zoom 1."""

    width: int = 640
    height: int = 360
    hfov_deg: float = 60.0

    def intrinsics(self, zoom: float) -> Tuple[float, float, float, float]:
        """fx, fy, cx, cy at a zoom factor."""
        fx = zoom * (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        return fx, fx, self.width / 2.0, self.height / 2.0


@dataclass
class _WorldObject:
    sprite: Sprite
    azimuth: SmoothPath
    elevation: SmoothPath
    base: Tuple[float, float, float]   # azimuth, elevation, angular size (rad)
    size_wobble: SmoothPath

    def at(self, t: float) -> Tuple[float, float, float]:
        a0, e0, size = self.base
        return a0 + self.azimuth(t), e0 + self.elevation(t), size * math.exp(self.size_wobble(t))


@dataclass(frozen=True)
class SceneEvent:
    """A scripted moment: the target occluded or out of the camera's reach, or the head slewed away.

    `occlusion`: a panel hides the target. `exit`: the target leaves for a direction far outside the
    view (`value` rad to its left) and comes back to its path at the end. `slew`: the head is driven
    at `value` rad/s in pan whatever the controller commands (an operator or a vehicle turning).
    """

    kind: str
    start_s: float
    duration_s: float
    value: float = 0.0

    def active(self, t: float) -> bool:
        """Whether the event is in force at time `t`."""
        return self.start_s <= t < self.start_s + self.duration_s


EVENT_KINDS = ('occlusion', 'exit', 'slew')
EXIT_OFFSET_RAD = 1.2  # far outside a 60-degree view
# How far the target sweeps left and right of its home direction at most: past a 60-degree view's edge,
# so a head that does not follow loses it.
TARGET_SWEEP_DEG = math.degrees(0.6)


def parse_events(text: str) -> List[SceneEvent]:
    """Read events written as `kind@start+duration[:value]`, comma separated.

    For example `occlusion@8+2,exit@14+3,slew@20+0.6:1.5` (times in seconds of simulated time).
    """
    events = []
    for item in filter(None, (part.strip() for part in text.split(','))):
        try:
            kind, timing = item.split('@')
            timing, _, value = timing.partition(':')
            start, duration = timing.split('+')
            event = SceneEvent(kind, float(start), float(duration),
                               float(value) if value else (EXIT_OFFSET_RAD if kind == 'exit' else 0.0))
        except ValueError:
            raise ValueError(f'event {item!r}: write kind@start+duration[:value], '
                             'e.g. occlusion@8+2') from None
        if kind not in EVENT_KINDS or not event.duration_s > 0:
            raise ValueError(f'event {item!r}: kind must be one of {", ".join(EVENT_KINDS)}, duration > 0')
        events.append(event)
    return events


def scripted_pan_rate(events: Sequence[SceneEvent], t: float) -> Optional[float]:
    """Return the pan rate a slew event imposes at time `t`, or None when no slew is in force."""
    return next((e.value for e in events if e.kind == 'slew' and e.active(t)), None)


@dataclass(frozen=True)
class Rendered:
    """A frame and the target's true box (x, y, w, h; zeros when not visible)."""

    image: np.ndarray
    box_xywh: Tuple[float, float, float, float]
    visible: bool
    look_alikes: Tuple[Tuple[float, float, float, float], ...] = ()  # boxes of the distractors drawn


class PtzWorld:
    """The panorama, a moving target and look-alike distractors; renders what the camera sees."""

    def __init__(self, seed: int = 0, camera: CameraModel = CameraModel(), target_speed: float = 1.0,
                 target_size_deg: float = 5.0, distractors: int = 2, panorama_width: int = 4096,
                 events: Sequence[SceneEvent] = (), target_sweep_deg: float = TARGET_SWEEP_DEG) -> None:
        rng = np.random.default_rng(seed)
        self.camera = camera
        self.events = tuple(events)
        height = panorama_width // 4  # 360 x 90 degrees
        self.panorama = random_texture(rng, height, panorama_width, shapes=3000, shape_scale=90)
        self.px_per_rad = panorama_width / (2 * math.pi)
        size = math.radians(target_size_deg)
        sprite = random_sprite(rng)
        # Amplitudes in rad; periods in s. `target_speed` scales how fast the target sweeps.
        sweep = math.radians(target_sweep_deg)
        self.target = _WorldObject(sprite, SmoothPath(rng, sweep, 14.0 / target_speed),
                                   SmoothPath(rng, 0.12, 10.0 / target_speed), (0.0, 0.0, size),
                                   SmoothPath(rng, 0.3, 12.0))
        self.distractors: List[_WorldObject] = []
        for index in range(distractors):
            look = sprite.recoloured(rng, 0.3)
            offset = (index + 1) * rng.choice([-1, 1]) * rng.uniform(0.25, 0.5)
            base = (offset, rng.uniform(-0.1, 0.1), size * rng.uniform(0.8, 1.2))
            paths = (SmoothPath(rng, 0.3, 20.0), SmoothPath(rng, 0.05, 15.0))
            self.distractors.append(_WorldObject(look, *paths, base, SmoothPath(rng, 0.2, 12.0)))

    def make_head(self, limits: HeadLimits, state: HeadState) -> PtzHead:
        """Build the head for this world (VideoWorld's adds the window's end stop)."""
        return PtzHead(limits, state)

    def ended(self, t: float) -> bool:
        """Whether the world has run out by time `t`: never, the panorama is endless."""
        return False

    def target_direction(self, t: float) -> Tuple[float, float, float]:
        """Azimuth, elevation and angular size of the target at time `t` (exits included)."""
        azimuth, elevation, size = self.target.at(t)
        offset = sum(e.value for e in self.events if e.kind == 'exit' and e.active(t))
        return azimuth + offset, elevation, size

    def render(self, state: HeadState, t: float) -> Rendered:
        """Render what the camera sees at time `t` (seconds of simulated time)."""
        frame = self._background(state)
        look_alikes = tuple(filter(None, (self._draw(frame, obj, state, t) for obj in self.distractors)))
        box = self._draw(frame, self.target, state, t, self.target_direction(t))
        if any(e.kind == 'occlusion' and e.active(t) for e in self.events) and box is not None:
            self._occlude(frame, box)
            box = None
        if box is None:
            return Rendered(frame, (0.0, 0.0, 0.0, 0.0), False, look_alikes)
        return Rendered(frame, *self._clip(box), look_alikes)

    def _occlude(self, frame: np.ndarray, box) -> None:
        """Cover the target with a flat panel twice its size (a wall, a tree, a passing truck)."""
        x, y, w, h = box
        height, width = frame.shape[:2]
        x1, y1 = max(0, int(x - w / 2)), max(0, int(y - h / 2))
        x2, y2 = min(width, int(x + 1.5 * w)), min(height, int(y + 1.5 * h))
        if x2 > x1 and y2 > y1:
            frame[y1:y2, x1:x2] = (96, 92, 88)

    def _background(self, state: HeadState) -> np.ndarray:
        cam = self.camera
        fx, fy, cx, cy = cam.intrinsics(state.zoom)
        forward, right, down = camera_axes(state.pan, state.tilt)
        u = (np.arange(cam.width, dtype=np.float64) + 0.5 - cx) / fx
        v = (np.arange(cam.height, dtype=np.float64) + 0.5 - cy) / fy
        rays = forward + u[None, :, None] * right + v[:, None, None] * down
        azimuth = np.arctan2(rays[..., 1], rays[..., 0])
        elevation = np.arctan2(rays[..., 2], np.hypot(rays[..., 0], rays[..., 1]))
        # Azimuth grows to the left, panorama columns to the right; azimuth 0 is the middle column.
        map_x = ((math.pi - azimuth) % (2 * math.pi)) * self.px_per_rad
        map_y = (self.panorama.shape[0] / 2.0) - elevation * self.px_per_rad
        return cv2.remap(self.panorama, map_x.astype(np.float32), map_y.astype(np.float32), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REFLECT)

    def project(self, state: HeadState, azimuth: float, elevation: float) -> Optional[Tuple[float, float]]:
        """Pixel of a world direction, or None when it is behind the camera."""
        fx, fy, cx, cy = self.camera.intrinsics(state.zoom)
        forward, right, down = camera_axes(state.pan, state.tilt)
        d = direction(np.float64(azimuth), np.float64(elevation))
        depth = float(d @ forward)
        if depth <= 1e-3:
            return None
        return cx + fx * float(d @ right) / depth, cy + fy * float(d @ down) / depth

    def _draw(self, frame: np.ndarray, obj: _WorldObject, state: HeadState, t: float, where=None):
        azimuth, elevation, size = where or obj.at(t)
        pixel = self.project(state, azimuth, elevation)
        if pixel is None:
            return None
        side = self.camera.intrinsics(state.zoom)[0] * size
        if side < 2:
            return None
        return paste_sprite(frame, obj.sprite, pixel, side)

    def _clip(self, box) -> Tuple[Tuple[float, float, float, float], bool]:
        part, inside = clip_to_frame(box, self.camera.width, self.camera.height)
        if part[2] < 2 or part[3] < 2:
            return (0.0, 0.0, 0.0, 0.0), False
        return part, inside > 0.5
