"""A constant-velocity Kalman filter on the box centre, with the size smoothed in log space.

Noise scales with the target's size, so the same settings serve a 20 px drone and a 300 px person.
"""
import math
from typing import Sequence, Tuple

import numpy as np

Box = Tuple[float, float, float, float]

# State x, y, vx, vy (pixels, pixels per frame).
_F = np.array([[1, 0, 1, 0], [0, 1, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=np.float64)
_H = np.array([[1, 0, 0, 0], [0, 1, 0, 0]], dtype=np.float64)


class BoxMotion:
    """Predicts where the box will be next frame and folds in each new measurement."""

    def __init__(self, box_xywh: Sequence[float], position_noise: float = 0.05,
                 velocity_noise: float = 0.02, measurement_noise: float = 0.05) -> None:
        x, y, w, h = (float(v) for v in box_xywh)
        self.state = np.array([x + w / 2, y + h / 2, 0.0, 0.0])
        self.log_size = np.array([math.log(w), math.log(h)])
        self.noise = (position_noise, velocity_noise, measurement_noise)
        side = self.side
        self.covariance = np.diag([(measurement_noise * side) ** 2] * 2 + [(velocity_noise * side) ** 2] * 2)

    @property
    def side(self) -> float:
        """Geometric mean of the box's sides (pixels)."""
        return float(math.exp(self.log_size.mean()))

    @property
    def box(self) -> Box:
        """The current estimate as x, y, w, h."""
        w, h = np.exp(self.log_size)
        return float(self.state[0] - w / 2), float(self.state[1] - h / 2), float(w), float(h)

    @property
    def centre_sigma(self) -> float:
        """Standard deviation of the centre estimate (pixels, the larger axis)."""
        return float(math.sqrt(max(self.covariance[0, 0], self.covariance[1, 1])))

    def predict(self) -> Box:
        """Advance one frame; returns the predicted box."""
        q_position, q_velocity, _ = self.noise
        side = self.side
        process = np.diag([(q_position * side) ** 2] * 2 + [(q_velocity * side) ** 2] * 2)
        self.state = _F @ self.state
        self.covariance = _F @ self.covariance @ _F.T + process
        return self.box

    def update(self, box_xywh: Sequence[float], confidence: float, size_rate: float) -> Box:
        """Fold in a measured box; `confidence` in (0, 1] weights it, `size_rate` is the size's smoothing."""
        x, y, w, h = (float(v) for v in box_xywh)
        measurement_noise = self.noise[2] * self.side / max(confidence, 0.05)
        innovation = np.array([x + w / 2, y + h / 2]) - _H @ self.state
        s = _H @ self.covariance @ _H.T + np.eye(2) * measurement_noise ** 2
        gain = self.covariance @ _H.T @ np.linalg.inv(s)
        self.state = self.state + gain @ innovation
        self.covariance = (np.eye(4) - gain @ _H) @ self.covariance
        rate = min(1.0, max(0.0, size_rate * confidence))
        self.log_size = (1 - rate) * self.log_size + rate * np.log([max(w, 1.0), max(h, 1.0)])
        return self.box

    def shift(self, moved_box: Sequence[float]) -> None:
        """Move the estimate to where the camera's own motion put it (velocity kept, size rescaled)."""
        x, y, w, h = (float(v) for v in moved_box)
        self.state[:2] = (x + w / 2, y + h / 2)
        self.log_size = np.log([max(w, 1.0), max(h, 1.0)])

    def slow_down(self, factor: float) -> None:
        """Scale the velocity by `factor` (coasting through frames that are not trusted)."""
        self.state[2:] *= factor

    def stop(self) -> None:
        """Forget the velocity (a lost target's last motion says nothing about where it went)."""
        self.slow_down(0.0)
