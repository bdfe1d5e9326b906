"""The PTZ control law alone (ptz_controller_node over DDS: test_ptz_controller_node.py)."""
import math

import pytest

from siamtpn_ros.ptz.ptz_control import (angular_errors, AxisController, AxisGains, CommandHistory,
                                         head_pose_in_law_frame, HeadPoseHistory, intrinsics_from_fov,
                                         joint_velocities, PtzLaw, TargetRateEstimator, ZoomController,
                                         zoom_rate, ZoomGains)

DT = 1 / 30


def test_angular_error_signs_and_values() -> None:
    fx, fy, cx, cy = intrinsics_from_fov(90.0, 1280, 720)
    assert fx == pytest.approx(640.0)
    pan, tilt = angular_errors(1280, 360, fx, fy, cx, cy)
    assert pan == pytest.approx(math.pi / 4) and tilt == 0.0
    assert angular_errors(100, 600, fx, fy, cx, cy)[0] < 0 < angular_errors(100, 600, fx, fy, cx, cy)[1]


def test_deadband_gives_zero_and_no_integral() -> None:
    axis = AxisController(AxisGains(deadband=0.01))
    for _ in range(100):
        assert axis.update(0.009, DT) == 0.0
    assert axis.integral == 0.0


def test_rate_clamp_and_acceleration_limit() -> None:
    gains = AxisGains(kp=100.0, max_rate=1.0, max_accel=3.0)
    axis = AxisController(gains)
    outputs = [axis.update(0.5, DT) for _ in range(60)]
    steps = [b - a for a, b in zip([0.0] + outputs, outputs)]
    assert max(abs(s) for s in steps) <= gains.max_accel * DT + 1e-12
    assert max(outputs) == pytest.approx(1.0) and all(abs(o) <= 1.0 for o in outputs)


def test_anti_windup_keeps_integral_bounded_under_saturation() -> None:
    axis = AxisController(AxisGains(kp=100.0, ki=1.0, max_rate=0.5, integral_limit=10.0))
    for _ in range(300):
        axis.update(0.3, DT)
    assert axis.integral < 0.05, 'integral kept growing while the output was saturated'


def test_integral_is_limited() -> None:
    axis = AxisController(AxisGains(kp=0.0, ki=1.0, kd=0.0, integral_limit=0.2, max_rate=10.0))
    for _ in range(600):
        axis.update(0.1, DT)
    assert axis.integral == pytest.approx(0.2)


def test_zoom_band_centre_gate_and_edge() -> None:
    gains = ZoomGains(target_fraction=0.25, band=0.05, centre_gate=0.1, edge_margin=0.1)
    assert zoom_rate((600, 320, 64, 72), 1280, 720, gains) > 0          # small, centred: zoom in
    assert zoom_rate((300, 320, 64, 72), 1280, 720, gains) == 0.0       # small, off centre: wait
    assert zoom_rate((540, 270, 200, 180), 1280, 720, gains) == 0.0     # within band
    assert zoom_rate((400, 150, 480, 420), 1280, 720, gains) < 0        # too big: zoom out
    assert zoom_rate((10, 320, 64, 72), 1280, 720, gains) == -gains.max_rate  # near the edge


def test_zoom_hysteresis_zooms_on_to_half_the_band() -> None:
    gains = ZoomGains(target_fraction=0.25, band=0.08, centre_gate=0.1, edge_margin=0.1)
    zoom = ZoomController(gains)
    box = lambda fraction: (640 - 640 * fraction, 360 - 360 * fraction, 1280 * fraction, 720 * fraction)  # noqa
    assert zoom.update(box(0.18), 1280, 720) == 0.0      # inside the band: idle
    assert zoom.update(box(0.15), 1280, 720) > 0         # below it: zoom in ...
    assert zoom.update(box(0.18), 1280, 720) > 0         # ... and keep on inside the outer band
    assert zoom.update(box(0.22), 1280, 720) == 0.0      # within half the band: stop
    assert zoom.update(box(0.18), 1280, 720) == 0.0


def test_command_history_integrates_commanded_rotation() -> None:
    history = CommandHistory()
    history.record(10.0, 0.5, -0.2)
    history.record(10.2, 1.0, 0.0)
    pan, tilt = history.turned_since(10.1, 10.4)  # 0.1 s at 0.5 then 0.2 s at 1.0
    assert pan == pytest.approx(0.25) and tilt == pytest.approx(-0.02)
    assert history.turned_since(10.4, 10.4) == (0.0, 0.0)


def test_target_rate_estimator_follows_a_constant_rate_and_ignores_repeats() -> None:
    estimator = TargetRateEstimator(smoothing=0.5)
    for k in range(20):
        rate = estimator.update(k * 0.1, 0.3 * k * 0.1)
    assert rate == pytest.approx(0.3, rel=1e-3)
    assert estimator.update(1.9, 123.0) == rate  # the same image time again: no update
    assert estimator.update(5.0, 0.0) == 0.0     # after a long gap the estimate restarts


def test_feedforward_is_added_before_the_limits() -> None:
    axis = AxisController(AxisGains(kp=1.0, ki=0.0, kd=0.0, max_rate=1.0, max_accel=100.0))
    assert axis.update(0.0, DT, feedforward=0.4) == pytest.approx(0.4)
    assert axis.update(0.2, DT, feedforward=0.4) == pytest.approx(0.6)
    assert axis.update(2.0, DT, feedforward=0.4) == pytest.approx(1.0)  # clamped


def test_bad_gains_are_reported() -> None:
    assert AxisGains(kp=-1.0).problems() and AxisGains(max_rate=0.0).problems()
    assert ZoomGains(target_fraction=1.5).problems() and not ZoomGains().problems()


CAMERA = (*intrinsics_from_fov(60.0, 640, 360), 640, 360)
NODE_GAINS = AxisGains(kp=4.0, ki=0.1, kd=0.05, integral_limit=0.5, deadband=0.005, max_rate=1.5,
                       max_accel=4.0)  # ptz_controller_node's defaults


def _box_at(pan_error: float, tilt_error: float) -> tuple:
    """A 40 px box whose centre lies at the given angles from the optical axis."""
    fx, fy, cx, cy, _, _ = CAMERA
    u, v = cx + fx * math.tan(pan_error), cy + fy * math.tan(tilt_error)
    return (u - 20.0, v - 20.0, 40.0, 40.0)


def test_head_pose_history_interpolates_and_refuses_gaps() -> None:
    history = HeadPoseHistory(max_gap_s=0.5, max_hold_s=0.15)
    history.record(1.0, 0.0, 1.0)
    history.record(1.2, 0.2, 0.8)
    history.record(1.1, 9.0, 9.0)  # older than the newest: ignored
    assert history.at(1.05) == pytest.approx((0.05, 0.95))
    assert history.at(1.3) == pytest.approx((0.2, 0.8))  # just after the newest: the last pose
    assert history.at(0.9) is None and history.at(1.4) is None  # before it all; held too long
    history.record(2.0, 0.0, 0.0)
    assert history.at(1.6) is None  # 0.8 s between the samples around it: too far apart to trust


def test_head_pose_history_unwraps_a_continuous_pan() -> None:
    history = HeadPoseHistory()
    history.record(0.0, math.pi - 0.05, 0.0)
    history.record(0.1, -math.pi + 0.05, 0.0)  # 0.1 rad further on, reported across the ±π seam
    assert history.at(0.05)[0] == pytest.approx(math.pi)
    assert history.at(0.1)[0] == pytest.approx(math.pi + 0.05)


@pytest.mark.parametrize('pan_sign, tilt_sign', [(1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)])
def test_a_head_executing_the_commands_reports_poses_that_map_back_to_the_outputs(pan_sign, tilt_sign):
    names = ['zoom_joint', 'tilt_joint', 'pan_joint']  # any order
    positions = [1.0, -0.2, 0.3]
    start = head_pose_in_law_frame(names, positions, 'pan_joint', 'tilt_joint', pan_sign, tilt_sign)
    pan_rate, tilt_rate = joint_velocities(0.4, -0.1, pan_sign, tilt_sign)  # target right and above
    positions = [1.0, -0.2 + tilt_rate * 0.5, 0.3 + pan_rate * 0.5]       # the head turns for 0.5 s
    end = head_pose_in_law_frame(names, positions, 'pan_joint', 'tilt_joint', pan_sign, tilt_sign)
    assert (end[0] - start[0], end[1] - start[1]) == pytest.approx((0.2, -0.05))
    assert pan_rate < 0 if pan_sign > 0 else pan_rate > 0  # REP 103: turning right is negative pan
    assert head_pose_in_law_frame(names[:2], positions, 'pan_joint', 'tilt_joint', 1.0, 1.0) is None
    assert head_pose_in_law_frame(names, [1.0, math.nan, 0.0], 'pan_joint', 'tilt_joint', 1.0, 1.0) is None


def _end_stop_run(observe: bool, seconds: float = 8.0) -> list:
    """The head against an end stop: it never turns, the target stays 0.1 rad below the centre."""
    law = PtzLaw(NODE_GAINS, ZoomGains(), period_s=DT)
    tilts = []
    for k in range(int(seconds / DT)):
        t = k * DT
        if observe:
            law.observe_head(t, 0.0, 0.0)
        _, tilt, _ = law.step(_box_at(0.0, 0.1), 0.0, t if k % 2 == 0 else None, t, CAMERA)
        tilts.append(tilt)
    return tilts


def test_a_head_at_an_end_stop_does_not_wind_the_command_up_when_its_pose_is_measured() -> None:
    measured = _end_stop_run(observe=True)
    # P on the 0.1 rad error, plus the bounded integral: about 0.4 rad/s against the stop, steady.
    assert max(measured) < NODE_GAINS.kp * 0.1 + NODE_GAINS.ki * NODE_GAINS.integral_limit + 0.02
    assert abs(measured[-1] - measured[len(measured) // 2]) < 0.06
    # From the commanded angles alone the unmoved target seems to move at the commanded rate, and
    # the feedforward drives the command to the rate limit (what the real-footage demo showed).
    assert _end_stop_run(observe=False)[-1] == pytest.approx(NODE_GAINS.max_rate)


def test_measured_poses_still_give_the_feedforward_of_a_moving_target() -> None:
    """A head that turns as commanded (one tick late) follows a target at 0.3 rad/s with a small error."""
    law = PtzLaw(NODE_GAINS, ZoomGains(), period_s=DT)
    head, output, errors = 0.0, 0.0, []
    for k in range(int(6.0 / DT)):
        t = k * DT
        head += output * DT
        law.observe_head(t, head, 0.0)
        error = 0.3 * t - head
        output, _, _ = law.step(_box_at(error, 0.0), 0.0, t, t, CAMERA)
        errors.append(error)
    assert law.rate_estimators[0].rate == pytest.approx(0.3, abs=0.02)
    assert max(abs(e) for e in errors[-60:]) < 0.01
