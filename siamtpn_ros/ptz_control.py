"""The PTZ control law, free of ROS: angular error to pan/tilt rates, box size to zoom rate."""
import math
from dataclasses import dataclass
from typing import Optional, Tuple


@dataclass(frozen=True)
class AxisGains:
    """PID gains and limits of one axis (angles in rad, rates in rad/s)."""

    kp: float = 2.0
    ki: float = 0.1
    kd: float = 0.05
    integral_limit: float = 0.5
    deadband: float = 0.005
    max_rate: float = 1.5
    max_accel: float = 4.0

    def problems(self) -> list:
        """Reasons these values are unusable (empty when fine)."""
        out = [f'{name} must be >= 0' for name in ('kp', 'ki', 'kd', 'integral_limit', 'deadband')
               if getattr(self, name) < 0 or not math.isfinite(getattr(self, name))]
        out += [f'{name} must be > 0' for name in ('max_rate', 'max_accel')
                if not getattr(self, name) > 0 or not math.isfinite(getattr(self, name))]
        return out


class AxisController:
    """PID on the angle: integral with anti-windup, derivative on the measurement, rate and accel limits."""

    def __init__(self, gains: AxisGains) -> None:
        self.gains = gains
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self.previous_error: Optional[float] = None
        self.output = 0.0

    def update(self, error: float, dt: float) -> float:
        """Rate command for an angular error (rad) measured `dt` seconds after the previous one."""
        g = self.gains
        inside_deadband = abs(error) < g.deadband
        effective = 0.0 if inside_deadband else error
        derivative = 0.0
        if self.previous_error is not None and dt > 0:
            derivative = (error - self.previous_error) / dt
        self.previous_error = error
        candidate = self.integral + effective * dt
        candidate = max(-g.integral_limit, min(g.integral_limit, candidate))
        unclamped = g.kp * effective + g.ki * candidate + g.kd * derivative
        saturated = abs(unclamped) > g.max_rate and math.copysign(1, unclamped) == math.copysign(1, effective)
        if not saturated:  # anti-windup: stop integrating while the output is saturated the same way
            self.integral = candidate
        command = g.kp * effective + g.ki * self.integral + g.kd * derivative
        if inside_deadband:
            command = 0.0
        command = max(-g.max_rate, min(g.max_rate, command))
        step = g.max_accel * dt
        self.output = max(self.output - step, min(self.output + step, command))
        return self.output


@dataclass(frozen=True)
class ZoomGains:
    """Keep the target's size fraction of the frame within target ± band."""

    target_fraction: float = 0.25
    band: float = 0.08
    gain: float = 1.0
    max_rate: float = 0.5
    centre_gate: float = 0.1
    edge_margin: float = 0.1

    def problems(self) -> list:
        out = []
        if not 0 < self.target_fraction < 1:
            out.append('zoom_target_fraction must be in (0, 1)')
        if not 0 <= self.band < self.target_fraction:
            out.append('zoom_band must be in [0, zoom_target_fraction)')
        if self.gain < 0 or self.max_rate <= 0:
            out.append('zoom_gain must be >= 0 and zoom_max_rate > 0')
        if not 0 < self.centre_gate <= 1 or not 0 <= self.edge_margin < 0.5:
            out.append('zoom_centre_gate must be in (0, 1], zoom_edge_margin in [0, 0.5)')
        return out


def zoom_rate(box_xywh: Tuple[float, float, float, float], width: int, height: int,
              gains: ZoomGains) -> float:
    """Zoom rate (1/s, positive zooms in) from the box's size and position in the frame."""
    x, y, w, h = box_xywh
    margin_x, margin_y = gains.edge_margin * width, gains.edge_margin * height
    near_edge = x < margin_x or y < margin_y or x + w > width - margin_x or y + h > height - margin_y
    fraction = max(w / width, h / height)
    if near_edge:
        return -gains.max_rate
    offset = max(abs(x + w / 2 - width / 2) / width, abs(y + h / 2 - height / 2) / height)
    error = gains.target_fraction - fraction
    if abs(error) <= gains.band:
        return 0.0
    if error > 0 and offset > gains.centre_gate:
        return 0.0  # zoom in only while the target is near the centre
    return max(-gains.max_rate, min(gains.max_rate, gains.gain * error / gains.target_fraction))


def angular_errors(u: float, v: float, fx: float, fy: float, cx: float, cy: float) -> Tuple[float, float]:
    """Pan and tilt angle (rad) from the optical axis to pixel (u, v): atan((u-cx)/fx), atan((v-cy)/fy)."""
    return math.atan((u - cx) / fx), math.atan((v - cy) / fy)


def intrinsics_from_fov(hfov_deg: float, width: int, height: int) -> Tuple[float, float, float, float]:
    """fx, fy, cx, cy of a pinhole camera with square pixels and the given horizontal field of view."""
    fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return fx, fx, width / 2.0, height / 2.0
