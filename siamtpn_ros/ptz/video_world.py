"""A digital PTZ camera over real video: a window into each recorded frame (no ROS here).

The window's width is `window_fraction` of the recorded frame's at zoom 1 and shrinks as 1/zoom; it
is resampled to the output size and published as the pinhole camera `CameraModel(width, height,
hfov_deg)` at that zoom. That fixes the recorded frame's focal length f (pixels): the window at zoom 1
spans hfov_deg, so fx = f·width / window width. The head's pan and tilt move the window's centre by
f pixels per radian: u = cx - f·pan, v = cy + f·tilt (REP 103: positive pan turns left, positive tilt
down), the pinhole's own scale at its centre. So a command moves the target in the window as far as
CameraInfo says it should, wherever the window is in the frame (a tangent mapping would make the loop
gain grow to 1/cos²(pan) towards the frame's sides). A crop is not a re-projection away from the
window's centre: at zoom 1 and 60 degrees its edge lies at 33 degrees by the crop, 30 by the pinhole
(less as zoom narrows the view); the controller drives the target to the centre, where both agree.

The edge rule: the window never leaves the frame. The head meets an end stop there: the window's
centre is held where the window touches the edge and the rate pushing outwards drops to zero (as the
head's tilt range does); zooming out at the edge slides the window inwards. The pose reported is the
held one.

Time: frame i is shown from t = i / fps; after the last frame the world holds it (`end='hold'`) or
starts again (`end='loop'`).
"""
import math
import pathlib
from dataclasses import dataclass
from typing import Callable, Dict, Iterable, Optional, Tuple

import cv2
import numpy as np

from siamtpn_core.synthetic import clip_to_frame
from .ptz_scene import CameraModel, HeadLimits, HeadState, PtzHead, Rendered
from .video_sources import FrameSource, is_bag, open_source

Box = Tuple[float, float, float, float]
END_RULES = ('hold', 'loop')


@dataclass(frozen=True)
class WindowGeometry:
    """Where the window lies in a recorded frame for a head pose, and how it maps to the output."""

    frame_width: int
    frame_height: int
    camera: CameraModel
    window_fraction: float = 0.5

    def problems(self) -> list:
        """Reasons this window cannot work on this frame (empty when fine)."""
        if not 0 < self.window_fraction <= 1:
            return ['window_fraction must be in (0, 1]']
        width, height = self.window_size(1.0)
        if height > self.frame_height + 1e-9:
            return [f'a {self.camera.width}x{self.camera.height} window {width:.0f} px wide is {height:.0f} '
                    f'px tall: more than the {self.frame_height} px frame (lower window_fraction)']
        return []

    @property
    def focal_px(self) -> float:
        """Focal length of the recorded frame, in its pixels."""
        half_width = self.window_fraction * self.frame_width / 2.0
        return half_width / math.tan(math.radians(self.camera.hfov_deg) / 2.0)

    def window_size(self, zoom: float) -> Tuple[float, float]:
        """Width and height of the window (frame pixels) at a zoom; the output's aspect ratio."""
        width = self.window_fraction * self.frame_width / zoom
        return width, width * self.camera.height / self.camera.width

    def scale(self, zoom: float) -> float:
        """Output pixels per frame pixel at a zoom."""
        return self.camera.width / self.window_size(zoom)[0]

    def centre(self, pan: float, tilt: float) -> Tuple[float, float]:
        """Frame pixel on the head's optical axis (not limited to the frame)."""
        f = self.focal_px
        return self.frame_width / 2.0 - f * pan, self.frame_height / 2.0 + f * tilt

    def pose(self, u: float, v: float) -> Tuple[float, float]:
        """Pan and tilt that put frame pixel (u, v) on the optical axis."""
        f = self.focal_px
        return (self.frame_width / 2.0 - u) / f, (v - self.frame_height / 2.0) / f

    def centre_limits(self, zoom: float) -> Tuple[Tuple[float, float], Tuple[float, float]]:
        """Range of the window's centre, (u_min, u_max) and (v_min, v_max), that keeps it in the frame."""
        width, height = self.window_size(zoom)
        return ((width / 2.0, self.frame_width - width / 2.0),
                (height / 2.0, self.frame_height - height / 2.0))

    def window(self, state: HeadState) -> Box:
        """Return the window for a pose, held inside the frame: x, y, w, h in frame pixels."""
        (u_lo, u_hi), (v_lo, v_hi) = self.centre_limits(state.zoom)
        u, v = self.centre(state.pan, state.tilt)
        width, height = self.window_size(state.zoom)
        return min(max(u, u_lo), u_hi) - width / 2.0, min(max(v, v_lo), v_hi) - height / 2.0, width, height

    def at_edge(self, state: HeadState, tolerance_px: float = 0.5) -> Tuple[bool, bool]:
        """Whether the window touches a side edge (pan) and a top or bottom edge (tilt)."""
        (u_lo, u_hi), (v_lo, v_hi) = self.centre_limits(state.zoom)
        u, v = self.centre(state.pan, state.tilt)
        return (u <= u_lo + tolerance_px or u >= u_hi - tolerance_px,
                v <= v_lo + tolerance_px or v >= v_hi - tolerance_px)

    def hold_inside(self, state: HeadState) -> None:
        """Apply the end stop: move the pose back to the edge and zero the rates pushing outwards."""
        (u_lo, u_hi), (v_lo, v_hi) = self.centre_limits(state.zoom)
        u, v = self.centre(state.pan, state.tilt)
        held_u, held_v = min(max(u, u_lo), u_hi), min(max(v, v_lo), v_hi)
        pan, tilt = self.pose(held_u, held_v)
        if held_u != u:
            state.pan = pan
            # Panning left (positive) moves the window left, towards smaller u.
            if (held_u < u) == (state.pan_rate < 0):
                state.pan_rate = 0.0
        if held_v != v:
            state.tilt = tilt
            if (held_v < v) == (state.tilt_rate > 0):
                state.tilt_rate = 0.0

    def to_output(self, box: Box, state: HeadState) -> Box:
        """Map a frame box (x, y, w, h) to output pixels, for the window of this pose."""
        x0, y0, _, _ = self.window(state)
        s = self.scale(state.zoom)
        return (box[0] - x0) * s, (box[1] - y0) * s, box[2] * s, box[3] * s

    def render(self, frame: np.ndarray, state: HeadState) -> np.ndarray:
        """Resample the window of `frame` (H x W x 3) to the output size."""
        x0, y0, _, _ = self.window(state)
        s = self.scale(state.zoom)
        # Pixel centres: output pixel i + 0.5 looks at frame coordinate x0 + (i + 0.5) / s.
        matrix = np.array([[s, 0.0, s * (0.5 - x0) - 0.5], [0.0, s, s * (0.5 - y0) - 0.5]])
        return cv2.warpAffine(frame, matrix, (self.camera.width, self.camera.height), flags=cv2.INTER_LINEAR,
                              borderMode=cv2.BORDER_REPLICATE)


class WindowHead(PtzHead):
    """The PTZ head of a digital camera: the head model, then the window's end stop."""

    def __init__(self, geometry: WindowGeometry, limits: HeadLimits = HeadLimits(),
                 state: Optional[HeadState] = None) -> None:
        super().__init__(limits, state)
        self.geometry = geometry
        geometry.hold_inside(self.state)

    def step(self, dt: float) -> None:
        """Advance the head by `dt` seconds, held inside the frame."""
        super().step(dt)
        self.geometry.hold_inside(self.state)


class VideoWorld:
    """A recorded sequence seen through the window; `render(state, t)` as `PtzWorld` has it."""

    def __init__(self, source: FrameSource, camera: CameraModel = CameraModel(), fps: float = 10.0,
                 window_fraction: float = 0.5, end: str = 'hold') -> None:
        if end not in END_RULES:
            raise ValueError(f'end must be one of {", ".join(END_RULES)}, not {end!r}')
        if not fps > 0:
            raise ValueError('fps must be > 0')
        self.source, self.camera, self.fps, self.end = source, camera, fps, end
        width, height = source.frame_size
        self.geometry = WindowGeometry(width, height, camera, window_fraction)
        reasons = self.geometry.problems()
        if reasons:
            raise ValueError(f'{source.name}: ' + '; '.join(reasons))

    def __len__(self) -> int:
        return len(self.source)

    def frame_index(self, t: float) -> int:
        """Index of the recorded frame shown at time `t` (seconds from the first frame)."""
        index = int(math.floor(max(t, 0.0) * self.fps + 1e-6))
        return index % len(self.source) if self.end == 'loop' else min(index, len(self.source) - 1)

    def ended(self, t: float) -> bool:
        """Whether the last frame has been shown by time `t` (always False when looping)."""
        return self.end == 'hold' and int(math.floor(max(t, 0.0) * self.fps + 1e-6)) >= len(self.source) - 1

    def target_direction(self, t: float) -> Tuple[float, float, float]:
        """Azimuth and elevation that centre the target at time `t`, and its angular width (0 when absent)."""
        box = self.source.box(self.frame_index(t))
        if box is None:
            return 0.0, 0.0, 0.0
        pan, tilt = self.geometry.pose(box[0] + box[2] / 2.0, box[1] + box[3] / 2.0)
        return pan, -tilt, box[2] / self.geometry.focal_px

    def make_head(self, limits: HeadLimits, state: HeadState) -> WindowHead:
        """Build the head for this world: the given limits, plus the window's end stop."""
        return WindowHead(self.geometry, limits, state)

    def render(self, state: HeadState, t: float) -> Rendered:
        """Render the window at time `t`, with the target's box in it (clipped, as PtzWorld does)."""
        index = self.frame_index(t)
        image = self.geometry.render(self.source.frame(index), state)
        box = self.source.box(index)
        if box is None:
            return Rendered(image, (0.0, 0.0, 0.0, 0.0), False)
        mapped = self.geometry.to_output(box, state)
        part, inside = clip_to_frame(mapped, self.camera.width, self.camera.height)
        if part[2] < 2 or part[3] < 2:
            return Rendered(image, (0.0, 0.0, 0.0, 0.0), False)
        return Rendered(image, part, inside > 0.5)


def windowed_worlds(root: str, only: Iterable[str], camera: CameraModel,
                    report: Callable[[str], None] = print) -> Dict[str, VideoWorld]:
    """Open the recordings under `root` (frame folders with ground truth, bags) large enough for the window.

    Large enough: the window at zoom 1 needs no upscaling, and the first frame has a box to start from.
    `report` is told why each recording left out was.
    """
    wanted = set(only)
    worlds = {}
    for folder in sorted(pathlib.Path(root).iterdir()):
        if not ((folder / 'groundtruth.txt').is_file() or is_bag(str(folder))):
            continue
        if wanted and folder.name not in wanted:
            continue
        try:
            world = VideoWorld(open_source(str(folder)), camera)
        except ValueError as exc:  # SequenceError, or a window that does not fit the frame
            report(f'  {folder.name}: skipped ({exc})')
            continue
        if world.geometry.scale(1.0) > 1.0:
            width, height = world.source.frame_size
            report(f'  {folder.name}: skipped, {width}x{height} is too small for a {camera.width} px window '
                   'at half its width')
            continue
        if world.source.box(0) is None:
            report(f'  {folder.name}: skipped, no ground-truth box on its first frame')
            continue
        worlds[folder.name] = world
    return worlds
