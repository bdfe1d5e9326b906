"""ptz_controller_node: keeps the tracked target centred and sized with pan/tilt/zoom velocity commands."""
import sys
import time
from typing import List, Optional

from geometry_msgs.msg import Twist
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import CameraInfo, JointState
from vision_msgs.msg import Detection2D

from ..common.node_runner import run_node
from .ptz_control import (angular_errors, AxisController, AxisGains, CommandHistory, intrinsics_from_fov,
                          TargetRateEstimator, ZoomController, ZoomGains)

DEFAULTS = {
    'rate_hz': 30.0, 'timeout_s': 0.5, 'hfov_deg': 60.0, 'image_width': 1280, 'image_height': 720,
    'pan_joint': 'pan_joint', 'tilt_joint': 'tilt_joint', 'zoom_joint': 'zoom_joint',
    'pan_sign': 1.0, 'tilt_sign': 1.0,
    'kp': 4.0, 'ki': 0.1, 'kd': 0.05, 'integral_limit': 0.5, 'deadband_rad': 0.005,
    'max_rate': 1.5, 'max_accel': 4.0,
    'zoom_target_fraction': 0.25, 'zoom_band': 0.08, 'zoom_gain': 1.0, 'zoom_max_rate': 0.5,
    'zoom_centre_gate': 0.1, 'zoom_edge_margin': 0.1, 'compensate_latency': True, 'feedforward': 0.9,
}


def gains_from(values: dict) -> tuple:
    """Build the axis and zoom gains from parameter values."""
    axis = AxisGains(kp=values['kp'], ki=values['ki'], kd=values['kd'],
                     integral_limit=values['integral_limit'], deadband=values['deadband_rad'],
                     max_rate=values['max_rate'], max_accel=values['max_accel'])
    zoom = ZoomGains(target_fraction=values['zoom_target_fraction'], band=values['zoom_band'],
                     gain=values['zoom_gain'], max_rate=values['zoom_max_rate'],
                     centre_gate=values['zoom_centre_gate'], edge_margin=values['zoom_edge_margin'])
    return axis, zoom


def problems(values: dict) -> List[str]:
    """Every reason the parameter set is unusable."""
    axis, zoom = gains_from(values)
    out = axis.problems() + zoom.problems()
    if not values['rate_hz'] > 0 or not values['timeout_s'] > 0:
        out.append('rate_hz and timeout_s must be > 0')
    if not 0 < values['hfov_deg'] < 180 or values['image_width'] <= 0 or values['image_height'] <= 0:
        out.append('hfov_deg must be in (0, 180) and image_width/height > 0')
    if values['pan_sign'] not in (-1.0, 1.0) or values['tilt_sign'] not in (-1.0, 1.0):
        out.append('pan_sign and tilt_sign must be 1.0 or -1.0')
    if not 0.0 <= values['feedforward'] <= 1.5:
        out.append('feedforward must be in [0, 1.5]')
    return out


class PtzControllerNode(Node):
    """Detections in, JointState velocities and Twist out at a fixed rate."""

    def __init__(self) -> None:
        super().__init__('ptz_controller_node')
        for name, default in DEFAULTS.items():
            self.declare_parameter(name, default,
                                   ParameterDescriptor(description=f'see config/ptz.yaml: {name}'))
        self.values = {name: self.get_parameter(name).value for name in DEFAULTS}
        reasons = problems(self.values)
        if reasons:
            raise ValueError('invalid parameters: ' + '; '.join(reasons))
        axis, self.zoom_gains = gains_from(self.values)
        self.pan, self.tilt = AxisController(axis), AxisController(axis)
        self.history = CommandHistory()
        self.zoom = ZoomController(self.zoom_gains)
        self.rate_estimators = (TargetRateEstimator(), TargetRateEstimator())
        self.commanded = [0.0, 0.0]  # head angles commanded so far, a fixed frame for target rates
        self.fresh_detection = False
        self.camera: Optional[CameraInfo] = None
        self.detection: Optional[Detection2D] = None
        self.detection_time = 0.0
        self.last_update = None
        self.active = False
        self.cmd_pub = self.create_publisher(JointState, '~/cmd', 10)
        self.twist_pub = self.create_publisher(Twist, '~/cmd_twist', 10)
        self.create_subscription(Detection2D, 'detection', self._on_detection, 10)
        self.create_subscription(CameraInfo, 'camera_info', self._on_camera_info, 10)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.timer = self.create_timer(1.0 / self.values['rate_hz'], self._step)

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        values = dict(self.values)
        for parameter in parameters:
            if parameter.name in DEFAULTS:
                expected = type(DEFAULTS[parameter.name])
                if type(parameter.value) is not expected:
                    return SetParametersResult(successful=False,
                                               reason=f'{parameter.name} must be {expected.__name__}')
                values[parameter.name] = parameter.value
        reasons = problems(values)
        if reasons:
            return SetParametersResult(successful=False, reason='; '.join(reasons))
        self.values = values
        axis, self.zoom_gains = gains_from(values)
        self.pan.gains = self.tilt.gains = axis
        self.zoom.gains = self.zoom_gains
        return SetParametersResult(successful=True)

    def _on_camera_info(self, msg: CameraInfo) -> None:
        if msg.k[0] > 0 and msg.k[4] > 0 and msg.width > 0 and msg.height > 0:
            self.camera = msg

    def _on_detection(self, msg: Detection2D) -> None:
        self.detection = msg
        self.detection_time = time.monotonic()
        self.fresh_detection = True

    def _intrinsics(self) -> tuple:
        if self.camera is not None:
            k = self.camera.k
            return k[0], k[4], k[2], k[5], self.camera.width, self.camera.height
        width, height = self.values['image_width'], self.values['image_height']
        return (*intrinsics_from_fov(self.values['hfov_deg'], width, height), width, height)

    def _detection_age(self) -> float:
        stamp = self.detection.header.stamp
        if stamp.sec == 0 and stamp.nanosec == 0:
            return time.monotonic() - self.detection_time
        now = self.get_clock().now().nanoseconds
        return max(0.0, (now - stamp.sec * 1_000_000_000 - stamp.nanosec) / 1e9)

    def _errors_now(self, u: float, v: float, now: float) -> tuple:
        """Angular errors of the detection, less the rotation commanded since its image was taken."""
        fx, fy, cx, cy, _, _ = self._intrinsics()
        pan_error, tilt_error = angular_errors(u, v, fx, fy, cx, cy)
        if self.values['compensate_latency']:
            turned_pan, turned_tilt = self.history.turned_since(now - self._detection_age(), now)
            pan_error, tilt_error = pan_error - turned_pan, tilt_error - turned_tilt
        return pan_error, tilt_error

    def _feedforward(self, errors: tuple) -> tuple:
        """Return the target's own angular rates (filtered) times `feedforward`; updated per new detection."""
        if self.fresh_detection:
            self.fresh_detection = False
            stamp = self.detection.header.stamp
            seen = stamp.sec + stamp.nanosec * 1e-9 if (stamp.sec or stamp.nanosec) else self.detection_time
            for estimator, commanded, error in zip(self.rate_estimators, self.commanded, errors):
                estimator.update(seen, commanded + error)
        gain = self.values['feedforward']
        return tuple(gain * e.rate for e in self.rate_estimators)

    def _stop(self) -> None:
        """One zero command, then silence until the next detection."""
        if self.active:
            self._publish(0.0, 0.0, 0.0)
            self.pan.reset()
            self.tilt.reset()
            self.history.clear()
            self.zoom.reset()
            for estimator in self.rate_estimators:
                estimator.reset()
            self.active = False
        self.last_update = None

    def _step(self) -> None:
        now = time.monotonic()
        if self.detection is None or self._detection_age() > self.values['timeout_s']:
            self._stop()
            return
        dt = 1.0 / self.values['rate_hz'] if self.last_update is None else now - self.last_update
        self.last_update = now
        # Advance the commanded head angles with the outputs in force since the last tick.
        self.commanded = [self.commanded[0] + self.pan.output * dt, self.commanded[1] + self.tilt.output * dt]
        _, _, _, _, width, height = self._intrinsics()
        bbox = self.detection.bbox
        u, v = bbox.center.position.x, bbox.center.position.y
        errors = self._errors_now(u, v, now)
        pan_ff, tilt_ff = self._feedforward(errors)
        pan_output = self.pan.update(errors[0], dt, pan_ff)
        tilt_output = self.tilt.update(errors[1], dt, tilt_ff)
        self.history.record(now, pan_output, tilt_output)
        # REP 103: positive pan turns left, so a target right of centre needs a negative pan rate.
        pan_rate = -self.values['pan_sign'] * pan_output
        tilt_rate = self.values['tilt_sign'] * tilt_output
        box = (u - bbox.size_x / 2, v - bbox.size_y / 2, bbox.size_x, bbox.size_y)
        self._publish(pan_rate, tilt_rate, self.zoom.update(box, width, height))
        self.active = True

    def _publish(self, pan: float, tilt: float, zoom: float) -> None:
        names = [self.values['pan_joint'], self.values['tilt_joint'], self.values['zoom_joint']]
        cmd = JointState(name=names, velocity=[float(pan), float(tilt), float(zoom)])
        cmd.header.stamp = self.get_clock().now().to_msg()
        self.cmd_pub.publish(cmd)
        twist = Twist()
        twist.angular.z, twist.angular.y, twist.linear.x = float(pan), float(tilt), float(zoom)
        self.twist_pub.publish(twist)


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of `ros2 run siamtpn_ros ptz_controller_node`."""
    argv = sys.argv if args is None else args
    if '--help' in argv or '-h' in argv:
        print('usage: ptz_controller_node --ros-args --params-file ptz.yaml '
              '-r detection:=/tracker_node/detection -r camera_info:=/camera/camera_info')
        return 0
    return run_node('ptz_controller_node', argv, PtzControllerNode)


if __name__ == '__main__':
    sys.exit(main())
