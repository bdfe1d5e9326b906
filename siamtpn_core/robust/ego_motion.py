"""Where a pan-tilt-zoom head's own motion moves things in the image (pure rotation and zoom).

Angles follow REP 103 as the rest of the project does: pan is the azimuth the camera looks at
(positive turns left), tilt the depression below the horizon (positive turns down). Between two
frames of a rotating camera every pixel moves by the rotation alone, whatever the depth of the scene,
so the shift of the search prior follows from the two head poses and the two intrinsics.
"""
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

import numpy as np

Box = Tuple[float, float, float, float]


@dataclass(frozen=True)
class CameraView:
    """A head pose (rad) and the pinhole intrinsics (pixels) in force at one frame."""

    pan: float
    tilt: float
    fx: float
    fy: float
    cx: float
    cy: float


def direction(azimuth: np.ndarray, elevation: np.ndarray) -> np.ndarray:
    """Return unit vectors (..., 3) for world angles (x forward, y left, z up)."""
    ce = np.cos(elevation)
    return np.stack([ce * np.cos(azimuth), ce * np.sin(azimuth), np.sin(elevation)], axis=-1)


def camera_axes(pan: float, tilt: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Forward, right and down unit vectors of the camera for a head pose."""
    forward = direction(np.float64(pan), np.float64(-tilt))
    right = np.array([math.sin(pan), -math.cos(pan), 0.0])
    down = np.cross(forward, right)
    return forward, right, down


def pixel_ray(view: CameraView, u: float, v: float) -> np.ndarray:
    """World direction (not normalised) seen at pixel (u, v)."""
    forward, right, down = camera_axes(view.pan, view.tilt)
    return forward + ((u - view.cx) / view.fx) * right + ((v - view.cy) / view.fy) * down


def project(view: CameraView, ray: np.ndarray) -> Optional[Tuple[float, float]]:
    """Pixel where a world direction appears, or None when it is behind the camera."""
    forward, right, down = camera_axes(view.pan, view.tilt)
    depth = float(ray @ forward)
    if depth <= 1e-3 * float(np.linalg.norm(ray)):
        return None
    return view.cx + view.fx * float(ray @ right) / depth, view.cy + view.fy * float(ray @ down) / depth


def transfer_box(box_xywh: Sequence[float], before: CameraView, after: CameraView) -> Optional[Box]:
    """Where a box seen in the `before` view lies in the `after` view, for a static target.

    The centre follows the rotation exactly; the size scales with the focal lengths (zoom). None
    when the centre ends up behind the camera.
    """
    x, y, w, h = (float(v) for v in box_xywh)
    moved = project(after, pixel_ray(before, x + w / 2, y + h / 2))
    if moved is None:
        return None
    w2, h2 = w * after.fx / before.fx, h * after.fy / before.fy
    return moved[0] - w2 / 2, moved[1] - h2 / 2, w2, h2
