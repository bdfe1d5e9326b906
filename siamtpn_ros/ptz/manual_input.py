"""The operator's own commands to the head, free of ROS: held pan/tilt/zoom rates and click-to-centre moves.

A held command is the velocity form of the controller's `~/cmd` (REP 103: positive pan turns left,
positive tilt turns down) and is good for `timeout_s` after it was issued: the sender repeats it while
the key is down, so a sender that goes away stops the head by going silent. A centre move turns the
head by the angles from the image centre to a clicked pixel, closed on the measured pose, and ends at
the goal or after its time limit, whichever comes first.
"""
import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

from .ptz_control import angular_errors, Camera

Rates = Tuple[float, float, float]   # pan rad/s, tilt rad/s, zoom 1/s


class ManualRefused(ValueError):
    """A manual command the controller does not forward; the message says why."""


@dataclass(frozen=True)
class ManualLimits:
    """The largest rates a manual command may ask for (larger ones are refused, not clamped)."""

    max_rate: float        # rad/s, pan and tilt
    max_zoom_rate: float   # 1/s


def manual_rates(names: Sequence[str], velocity: Sequence[float], joints: Sequence[str],
                 limits: ManualLimits) -> Rates:
    """Return (pan, tilt, zoom) of a velocity-form JointState; ManualRefused when it is not a usable one.

    `names` are the message's joint names: the three of `joints` in any order, or none at all with
    the three velocities in the order pan, tilt, zoom.
    """
    velocity, names = list(velocity), list(names)
    if names:
        if sorted(names) != sorted(joints) or len(velocity) != len(names):
            raise ManualRefused(f'expected velocities for exactly {", ".join(joints)}, got names {names} '
                                f'with {len(velocity)} velocities')
        velocity = [velocity[names.index(joint)] for joint in joints]
    elif len(velocity) != 3:
        raise ManualRefused(f'expected 3 velocities (pan, tilt, zoom), got {len(velocity)}')
    if not all(math.isfinite(v) for v in velocity):
        raise ManualRefused(f'velocities must be finite, got {velocity}')
    pan, tilt, zoom = velocity
    if max(abs(pan), abs(tilt)) > limits.max_rate or abs(zoom) > limits.max_zoom_rate:
        raise ManualRefused(f'velocities {velocity} out of range: pan and tilt at most {limits.max_rate:g} '
                            f'rad/s, zoom at most {limits.max_zoom_rate:g} 1/s')
    return pan, tilt, zoom


def command_age(stamp_s: float, now_s: float, arrival_s: float, now_monotonic: float) -> float:
    """How old a command is: since its stamp (when it has one) or its arrival, whichever is longer.

    The stamp alone would trust the sender's clock; the arrival alone would forget a command that
    spent long on its way.
    """
    since_arrival = now_monotonic - arrival_s
    return since_arrival if stamp_s <= 0 else max(since_arrival, now_s - stamp_s)


def centre_goal(u: float, v: float, camera: Camera, pose: Tuple[float, float]) -> Tuple[float, float]:
    """Return the pose (controller frame) bringing pixel (u, v) of an image taken at `pose` to the centre.

    ManualRefused when the pixel lies outside the image.
    """
    fx, fy, cx, cy, width, height = camera
    if not (math.isfinite(u) and math.isfinite(v) and 0 <= u <= width and 0 <= v <= height):
        raise ManualRefused(f'point ({u:g}, {v:g}) is outside the {width}x{height} image')
    pan_error, tilt_error = angular_errors(u, v, fx, fy, cx, cy)
    return pose[0] + pan_error, pose[1] + tilt_error


@dataclass(frozen=True)
class CentreGains:
    gain: float          # 1/s: rate per radian still to turn
    max_rate: float      # rad/s
    tolerance: float     # rad: close enough on both axes
    time_limit_s: float

    def problems(self) -> list:
        """Reasons these values are unusable (empty when fine)."""
        values = (self.gain, self.max_rate, self.tolerance, self.time_limit_s)
        if not all(math.isfinite(v) and v > 0 for v in values):
            return ['centre_gain, centre_tolerance_deg and centre_time_limit_s must be > 0']
        return []


class CentreMove:
    """One click-to-centre: a proportional turn, on the measured pose, to a goal pose (controller frame)."""

    def __init__(self, goal: Tuple[float, float], gains: CentreGains, started_s: float) -> None:
        self.goal, self.gains, self.started_s = goal, gains, started_s

    def rates(self, pose: Tuple[float, float], now_s: float) -> Optional[Tuple[float, float]]:
        """Return the (pan, tilt) outputs for the measured `pose`, or None once the move is over."""
        g = self.gains
        errors = (self.goal[0] - pose[0], self.goal[1] - pose[1])
        if now_s - self.started_s > g.time_limit_s or max(map(abs, errors)) <= g.tolerance:
            return None
        pan, tilt = (max(-g.max_rate, min(g.max_rate, g.gain * e)) for e in errors)
        return pan, tilt
