"""The PTZ control law, free of ROS: angular error to pan/tilt rates, box size to zoom rate."""
import math
from dataclasses import dataclass
from collections import deque
from typing import Deque, Optional, Sequence, Tuple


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

    def update(self, error: float, dt: float, feedforward: float = 0.0) -> float:
        """Rate command for an angular error (rad) measured `dt` seconds after the previous one.

        `feedforward` (rad/s) is added before the limits: the target's own angular rate, so the
        PID only has to correct the residual.
        """
        g = self.gains
        inside_deadband = abs(error) < g.deadband
        effective = 0.0 if inside_deadband else error
        derivative = 0.0
        if self.previous_error is not None and dt > 0:
            derivative = (error - self.previous_error) / dt
        self.previous_error = error
        candidate = self.integral + effective * dt
        candidate = max(-g.integral_limit, min(g.integral_limit, candidate))
        unclamped = g.kp * effective + g.ki * candidate + g.kd * derivative + feedforward
        saturated = abs(unclamped) > g.max_rate and math.copysign(1, unclamped) == math.copysign(1, effective)
        if not saturated:  # anti-windup: stop integrating while the output is saturated the same way
            self.integral = candidate
        command = g.kp * effective + g.ki * self.integral + g.kd * derivative
        command = feedforward if inside_deadband else command + feedforward
        command = max(-g.max_rate, min(g.max_rate, command))
        step = g.max_accel * dt
        self.output = max(self.output - step, min(self.output + step, command))
        return self.output


class TargetRateEstimator:
    """Low-pass estimate of the target's angular rate from successive (time, world angle) samples."""

    def __init__(self, smoothing: float = 0.5, max_gap_s: float = 0.5) -> None:
        self.smoothing = smoothing
        self.max_gap_s = max_gap_s
        self.reset()

    def reset(self) -> None:
        self.rate = 0.0
        self._last: Optional[Tuple[float, float]] = None

    def update(self, time_s: float, angle: float) -> float:
        """Add a sample (image time, target angle in a fixed frame); returns the filtered rate."""
        if self._last is not None:
            gap = time_s - self._last[0]
            if gap <= 0:
                return self.rate  # the same image again: nothing new
            if gap <= self.max_gap_s:
                raw = (angle - self._last[1]) / gap
                self.rate += (1.0 - self.smoothing) * (raw - self.rate)
            else:
                self.rate = 0.0
        self._last = (time_s, angle)
        return self.rate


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
              gains: ZoomGains, band: Optional[float] = None) -> float:
    """Zoom rate (1/s, positive zooms in) from the box's size and position in the frame.

    `band` overrides the gains' band (the controller narrows it while zooming, for hysteresis).
    """
    x, y, w, h = box_xywh
    margin_x, margin_y = gains.edge_margin * width, gains.edge_margin * height
    near_edge = x < margin_x or y < margin_y or x + w > width - margin_x or y + h > height - margin_y
    fraction = max(w / width, h / height)
    if near_edge:
        return -gains.max_rate
    offset = max(abs(x + w / 2 - width / 2) / width, abs(y + h / 2 - height / 2) / height)
    error = gains.target_fraction - fraction
    if abs(error) <= (gains.band if band is None else band):
        return 0.0
    if error > 0 and offset > gains.centre_gate:
        return 0.0  # zoom in only while the target is near the centre
    return max(-gains.max_rate, min(gains.max_rate, gains.gain * error / gains.target_fraction))


class ZoomController:
    """`zoom_rate` with hysteresis.

    Zooming starts outside the band and goes on to half of it, so the zoom does not chatter on the
    band's edge while the target's size wobbles.
    """

    def __init__(self, gains: ZoomGains) -> None:
        self.gains = gains
        self.engaged = False

    def reset(self) -> None:
        self.engaged = False

    def update(self, box_xywh: Tuple[float, float, float, float], width: int, height: int) -> float:
        """Zoom rate for this frame's box."""
        band = self.gains.band / 2 if self.engaged else self.gains.band
        rate = zoom_rate(box_xywh, width, height, self.gains, band)
        self.engaged = rate != 0.0
        return rate


def angular_errors(u: float, v: float, fx: float, fy: float, cx: float, cy: float) -> Tuple[float, float]:
    """Pan and tilt angle (rad) from the optical axis to pixel (u, v): atan((u-cx)/fx), atan((v-cy)/fy)."""
    return math.atan((u - cx) / fx), math.atan((v - cy) / fy)


def intrinsics_from_fov(hfov_deg: float, width: int, height: int) -> Tuple[float, float, float, float]:
    """fx, fy, cx, cy of a pinhole camera with square pixels and the given horizontal field of view."""
    fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return fx, fx, width / 2.0, height / 2.0


class CommandHistory:
    """Recent rate commands, to know how far the head has turned since an image was taken.

    A detection describes the target where it was when its image was exposed; the head has been
    turning since. Subtracting the rotation commanded since then (`turned_since`) from the measured
    error gives the error now, so a late detection is neither over- nor under-corrected.
    """

    def __init__(self, horizon_s: float = 2.0) -> None:
        self.horizon_s = horizon_s
        self._entries: Deque[Tuple[float, float, float]] = deque()  # (time, pan rate, tilt rate)

    def clear(self) -> None:
        self._entries.clear()

    def record(self, time_s: float, pan_rate: float, tilt_rate: float) -> None:
        """Rates (controller outputs, rad/s) in force from `time_s` until the next record."""
        self._entries.append((time_s, pan_rate, tilt_rate))
        while self._entries and self._entries[0][0] < time_s - self.horizon_s:
            self._entries.popleft()

    def turned_since(self, start_s: float, now_s: float) -> Tuple[float, float]:
        """Pan and tilt angles (rad) commanded between `start_s` and `now_s`."""
        pan = tilt = 0.0
        entries = list(self._entries)
        for index, (t, pan_rate, tilt_rate) in enumerate(entries):
            end = entries[index + 1][0] if index + 1 < len(entries) else now_s
            overlap = min(end, now_s) - max(t, start_s)
            if overlap > 0:
                pan += pan_rate * overlap
                tilt += tilt_rate * overlap
        return pan, tilt


class HeadPoseHistory:
    """The head's measured pan and tilt (controller frame, rad) by stamp, from its joint states.

    The target's own angular rate is its angle in a fixed frame over time: head angle plus the image
    error. Taken from the commanded angles, a head that does not turn as commanded (an end stop, a
    slow or stalled drive) makes the target seem to move at the commanded rate, and the feedforward
    then commands more: the command runs away. Measured angles at each image's stamp avoid that.
    """

    def __init__(self, horizon_s: float = 2.0, max_gap_s: float = 0.5, max_hold_s: float = 0.15) -> None:
        self.horizon_s = horizon_s
        self.max_gap_s = max_gap_s  # samples further apart are not interpolated between
        self.max_hold_s = max_hold_s  # how long after the newest sample its pose still stands
        self._samples: Deque[Tuple[float, float, float]] = deque()  # (stamp, pan unwrapped, tilt)

    def clear(self) -> None:
        self._samples.clear()

    def record(self, stamp_s: float, pan: float, tilt: float) -> None:
        """Add a measured pose; samples older than the newest are ignored.

        Pan is unwrapped (a continuous-pan head reports it within ±π): only differences matter here.
        """
        if self._samples:
            last_stamp, last_pan, _ = self._samples[-1]
            if stamp_s <= last_stamp:
                return
            pan = last_pan + math.remainder(pan - last_pan, 2 * math.pi)
        self._samples.append((stamp_s, pan, tilt))
        while self._samples[0][0] < stamp_s - self.horizon_s:
            self._samples.popleft()

    def latest(self) -> Optional[Tuple[float, float, float]]:
        """Return the newest sample (stamp, pan, tilt), or None before the first."""
        return self._samples[-1] if self._samples else None

    def at(self, stamp_s: float) -> Optional[Tuple[float, float]]:
        """Return the pose at `stamp_s`, interpolated; None when no samples lie close enough around it."""
        samples = list(self._samples)
        for (t0, pan0, tilt0), (t1, pan1, tilt1) in zip(samples, samples[1:]):
            if t0 <= stamp_s <= t1 and t1 - t0 <= self.max_gap_s:
                a = (stamp_s - t0) / (t1 - t0)
                return pan0 + a * (pan1 - pan0), tilt0 + a * (tilt1 - tilt0)
        if samples and 0.0 <= stamp_s - samples[-1][0] <= self.max_hold_s:
            return samples[-1][1], samples[-1][2]  # just after the newest sample: the head's last pose
        return None


def joint_velocities(pan_output: float, tilt_output: float, pan_sign: float,
                     tilt_sign: float) -> Tuple[float, float]:
    """Return the law's pan/tilt outputs as the head's joint velocities (REP 103: positive pan turns left).

    A positive pan output means the target is to the right, so the head must turn right: a negative
    pan velocity with the default signs.
    """
    return -pan_sign * pan_output, tilt_sign * tilt_output


def head_pose_in_law_frame(names: Sequence[str], positions: Sequence[float], pan_joint: str, tilt_joint: str,
                           pan_sign: float, tilt_sign: float) -> Optional[Tuple[float, float]]:
    """Return pan and tilt of a JointState's positions in the law's frame, or None if it lacks them.

    The inverse of `joint_velocities`: a head that executes the commands reports positions whose
    changes are the integrated outputs.
    """
    names = list(names)
    if pan_joint not in names or tilt_joint not in names or len(positions) != len(names):
        return None
    pan, tilt = positions[names.index(pan_joint)], positions[names.index(tilt_joint)]
    if not (math.isfinite(pan) and math.isfinite(tilt)):
        return None
    return -pan_sign * pan, tilt_sign * tilt


Camera = Tuple[float, float, float, float, int, int]  # fx, fy, cx, cy, width, height


class PtzLaw:
    """The whole control law of one head: a detection's box in, pan/tilt/zoom rates out, per tick.

    Pan and tilt: the angular error of the box centre, less the rotation commanded since its image
    was taken, through a PID each, plus a feedforward of the target's own angular rate (from the
    measured head pose at the image's stamp when `observe_head` has it, else from the commanded
    angles). Zoom: the
    box's size through the hysteresis controller. Outputs are in the controller's frame (positive
    pan output = target to the right); the caller applies the head's sign conventions.
    """

    def __init__(self, axis: AxisGains, zoom: ZoomGains, period_s: float, feedforward: float = 0.9,
                 compensate_latency: bool = True) -> None:
        self.pan, self.tilt = AxisController(axis), AxisController(axis)
        self.zoom = ZoomController(zoom)
        self.history = CommandHistory()
        self.rate_estimators = (TargetRateEstimator(), TargetRateEstimator())
        self.head_poses = HeadPoseHistory()  # measurements: kept across resets
        self._rates_measured: Optional[bool] = None  # the estimators' source: measured or commanded
        self.period_s = period_s
        self.feedforward = feedforward
        self.compensate_latency = compensate_latency
        self.commanded = [0.0, 0.0]  # head angles commanded so far, a fixed frame for target rates
        self.last_update: Optional[float] = None

    def set_gains(self, axis: AxisGains, zoom: ZoomGains) -> None:
        """Take new gains; the controllers' state is kept."""
        self.pan.gains = self.tilt.gains = axis
        self.zoom.gains = zoom

    def reset(self) -> None:
        """Forget everything (the head stopped)."""
        for part in (self.pan, self.tilt, self.zoom, *self.rate_estimators):
            part.reset()
        self.history.clear()
        self.last_update = None

    def observe_head(self, stamp_s: float, pan: float, tilt: float) -> None:
        """Record the head's measured angles (controller frame, rad) at `stamp_s` (the images' clock)."""
        self.head_poses.record(stamp_s, pan, tilt)

    def step(self, box_xywh: Tuple[float, float, float, float], age_s: float, fresh_seen_s: Optional[float],
             now_s: float, camera: Camera) -> Tuple[float, float, float]:
        """Rates for this tick: (pan, tilt) outputs in rad/s and the zoom rate in 1/s.

        `age_s` is how old the detection's image is; `fresh_seen_s` its time (any clock) when the
        detection is new since the last tick, else None.
        """
        dt = self.period_s if self.last_update is None else now_s - self.last_update
        self.last_update = now_s
        # Advance the commanded head angles with the outputs in force since the last tick.
        self.commanded = [self.commanded[0] + self.pan.output * dt, self.commanded[1] + self.tilt.output * dt]
        fx, fy, cx, cy, width, height = camera
        x, y, w, h = box_xywh
        errors = raw_errors = angular_errors(x + w / 2, y + h / 2, fx, fy, cx, cy)
        if self.compensate_latency:
            turned = self.history.turned_since(now_s - age_s, now_s)
            errors = (errors[0] - turned[0], errors[1] - turned[1])
        if fresh_seen_s is not None:
            self._estimate_target_rates(fresh_seen_s, raw_errors, errors)
        pan_ff, tilt_ff = (self.feedforward * e.rate for e in self.rate_estimators)
        pan_output = self.pan.update(errors[0], dt, pan_ff)
        tilt_output = self.tilt.update(errors[1], dt, tilt_ff)
        self.history.record(now_s, pan_output, tilt_output)
        return pan_output, tilt_output, self.zoom.update(box_xywh, width, height)

    def _estimate_target_rates(self, seen_s: float, raw_errors: Tuple[float, float],
                               errors_now: Tuple[float, float]) -> None:
        measured = self.head_poses.at(seen_s)
        if measured is not None:  # head pose and error both at the image's exposure
            angles = (measured[0] + raw_errors[0], measured[1] + raw_errors[1])
        else:
            angles = (self.commanded[0] + errors_now[0], self.commanded[1] + errors_now[1])
        source_measured = measured is not None
        if source_measured != self._rates_measured:  # the two frames differ by an offset: start over
            self._rates_measured = source_measured
            for estimator in self.rate_estimators:
                estimator.reset()
        for estimator, angle in zip(self.rate_estimators, angles):
            estimator.update(seen_s, angle)
