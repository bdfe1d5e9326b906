"""ptz_controller_node: keeps the tracked target centred and sized with pan/tilt/zoom velocity commands.

It is the one publisher of the head's command: the operator's own input comes here too (`~/manual`,
held rates in the velocity form of `~/cmd`; `~/centre`, a clicked pixel to bring to the image centre)
and is forwarded while the tracker has no target. Manual input while it has one stops the tracker
first (through `tracker_stop`); a held rate is forwarded only while younger than `manual_timeout_s`.
"""
import math
import sys
import time
from typing import List, Optional, Tuple

from geometry_msgs.msg import PointStamped, Twist
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2D

from ..common.messages import seconds_of
from ..common.node_runner import run_node
from .manual_input import (centre_goal, CentreGains, CentreMove, command_age, manual_rates, ManualLimits,
                           ManualRefused, Rates)
from .ptz_control import (AxisGains, head_pose_in_law_frame, intrinsics_from_fov, joint_velocities, PtzLaw,
                          ZoomGains)

# The tracker publishes its state latched and only on change: take the last one on connecting.
TRACKER_STATE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)

DEFAULTS = {
    'rate_hz': 30.0, 'timeout_s': 0.5, 'hfov_deg': 60.0, 'image_width': 1280, 'image_height': 720,
    'pan_joint': 'pan_joint', 'tilt_joint': 'tilt_joint', 'zoom_joint': 'zoom_joint',
    'pan_sign': 1.0, 'tilt_sign': 1.0,
    'kp': 4.0, 'ki': 0.1, 'kd': 0.05, 'integral_limit': 0.5, 'deadband_rad': 0.005,
    'max_rate': 1.5, 'max_accel': 4.0,
    'zoom_target_fraction': 0.25, 'zoom_band': 0.08, 'zoom_gain': 1.0, 'zoom_max_rate': 0.5,
    'zoom_centre_gate': 0.1, 'zoom_edge_margin': 0.1, 'compensate_latency': True, 'feedforward': 0.9,
    'manual_timeout_s': 0.3, 'centre_gain': 3.0, 'centre_tolerance_deg': 0.3, 'centre_time_limit_s': 3.0,
}
# The tracker states in which it has a target (IDLE: none); manual input then stops it first.
TARGET_STATES = ('TRACKING', 'UNCERTAIN', 'LOST')
POSE_MAX_AGE_S = 0.5   # a centre move stops when joint_states are older than this
# The first detection waits this long at most for the camera's CameraInfo: longer than Fast DDS's
# participant announcement period (3 s), within which a camera started beside the node is discovered.
CAMERA_INFO_WAIT_S = 3.5
THROTTLE_S = 2.0


def centre_gains_from(values: dict) -> CentreGains:
    """Build the click-to-centre gains from parameter values."""
    return CentreGains(gain=values['centre_gain'], max_rate=values['max_rate'],
                       tolerance=math.radians(values['centre_tolerance_deg']),
                       time_limit_s=values['centre_time_limit_s'])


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
    if not 0.0 < values['manual_timeout_s'] <= 0.5:
        out.append('manual_timeout_s must be in (0, 0.5]: the dead man stops the head within 0.5 s')
    return out + centre_gains_from(values).problems()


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
        axis, zoom = gains_from(self.values)
        v = self.values
        self.law = PtzLaw(axis, zoom, 1.0 / v['rate_hz'], v['feedforward'], v['compensate_latency'])
        self.fresh_detection = False
        self.camera: Optional[CameraInfo] = None
        self.camera_heard = False   # any CameraInfo arrived, usable or not
        self.camera_wait_since: Optional[float] = None
        self.detection: Optional[Detection2D] = None
        self.detection_time = 0.0
        self.active = False
        self.holding = False  # the tracker says it is not sure of the target: keep the head still
        self.tracker_state = ''
        # The operator's input: (joint rates, stamp s, arrival monotonic s) of the last held command.
        self.manual: Optional[Tuple[Rates, float, float]] = None
        self.centre: Optional[CentreMove] = None
        self._stopping_tracker = None   # the pending tracker_stop call
        # Every callback in the node's one default (mutually exclusive) group, on a single-threaded
        # executor: the manual state, the tracker's state and the tick never run at the same time.
        self.cmd_pub = self.create_publisher(JointState, '~/cmd', 10)
        self.twist_pub = self.create_publisher(Twist, '~/cmd_twist', 10)
        self.create_subscription(Detection2D, 'detection', self._on_detection, 10)
        self.camera_sub = self.create_subscription(CameraInfo, 'camera_info', self._on_camera_info, 10)
        self.state_sub = self.create_subscription(String, 'tracker_state', self._on_tracker_state,
                                                  TRACKER_STATE_QOS)
        self.create_subscription(JointState, 'joint_states', self._on_joint_states, 10)
        self.create_subscription(JointState, '~/manual', self._on_manual, 10)
        self.create_subscription(PointStamped, '~/centre', self._on_centre, 10)
        self.tracker_stop = self.create_client(Trigger, 'tracker_stop')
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
        self.law.set_gains(*gains_from(values))
        self.law.feedforward = values['feedforward']
        self.law.compensate_latency = values['compensate_latency']
        return SetParametersResult(successful=True)

    def _on_camera_info(self, msg: CameraInfo) -> None:
        self.camera_heard = True
        if msg.k[0] > 0 and msg.k[4] > 0 and msg.width > 0 and msg.height > 0:
            if self.camera is None and self.active:
                self.law.reset()   # the target's rate so far was reckoned with the parameters' camera
            self.camera = msg

    def _awaiting_camera_info(self, now: float) -> bool:
        """Whether to hold detections: no CameraInfo yet, and the wait for it is not over.

        The parameters' camera would put a 640 x 360 image's centre far off (a 1280 x 720 one's) and
        send the head away at full rate, and a camera started beside this node may take Fast DDS's
        announcement period (3 s) to be discovered: its CameraInfo is worth waiting for.
        """
        if self.camera_heard:
            return False
        if self.camera_wait_since is None:
            self.camera_wait_since = now
            self.get_logger().info(f'holding detections until the first CameraInfo on '
                                   f'{self.camera_sub.topic_name} (at most {CAMERA_INFO_WAIT_S:.1f} s)')
        if now - self.camera_wait_since < CAMERA_INFO_WAIT_S:
            return True
        self.camera_heard = True
        self.get_logger().warning(f'no CameraInfo on {self.camera_sub.topic_name} within '
                                  f'{CAMERA_INFO_WAIT_S:.1f} s: using hfov_deg, image_width and '
                                  'image_height until one arrives')
        return False

    def _on_joint_states(self, msg: JointState) -> None:
        stamp = seconds_of(msg.header)
        v = self.values
        pose = head_pose_in_law_frame(msg.name, msg.position, v['pan_joint'], v['tilt_joint'],
                                      v['pan_sign'], v['tilt_sign'])
        if pose is not None and stamp > 0:  # unstamped poses cannot be matched to images
            self.law.observe_head(stamp, *pose)

    def _on_tracker_state(self, msg: String) -> None:
        """Act only while the tracker is TRACKING: UNCERTAIN, LOST or IDLE stop the head at once."""
        self.tracker_state = msg.data
        self.holding = msg.data != 'TRACKING'
        if self.holding:
            self.detection = None
            self._stop()

    def _on_detection(self, msg: Detection2D) -> None:
        if self.holding:
            return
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

    def _fresh_seen(self) -> Optional[float]:
        """Return the time of a detection new since the last tick (stamp, else arrival), or None."""
        if not self.fresh_detection:
            return None
        self.fresh_detection = False
        stamp = self.detection.header.stamp
        return stamp.sec + stamp.nanosec * 1e-9 if (stamp.sec or stamp.nanosec) else self.detection_time

    def _stop(self) -> None:
        """One zero command, then silence until the next detection."""
        if self.active:
            self._publish(0.0, 0.0, 0.0)
            self.active = False
        self.law.reset()

    # --- the operator's input -------------------------------------------------------------------
    def _warn(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=THROTTLE_S)

    def _on_manual(self, msg: JointState) -> None:
        v = self.values
        try:
            rates = manual_rates(msg.name, msg.velocity, [v['pan_joint'], v['tilt_joint'], v['zoom_joint']],
                                 ManualLimits(v['max_rate'], v['zoom_max_rate']))
        except ManualRefused as exc:
            self._warn(f'~/manual refused: {exc}')
            return
        self.centre = None
        if not any(rates):   # released: stop now rather than when the last rate goes stale
            self.manual = None
            return
        self.manual = (rates, seconds_of(msg.header), time.monotonic())
        self._take_over_from_tracker()

    def _on_centre(self, msg: PointStamped) -> None:
        stamp = seconds_of(msg.header)
        pose = self.law.head_poses.at(stamp)
        if pose is None:
            self._warn(f'~/centre refused: no joint_states around its stamp {stamp:.3f} (the head pose '
                       'when the clicked image was taken)')
            return
        try:
            goal = centre_goal(msg.point.x, msg.point.y, self._intrinsics(), pose)
        except ManualRefused as exc:
            self._warn(f'~/centre refused: {exc}')
            return
        self.manual = None
        self.centre = CentreMove(goal, centre_gains_from(self.values), time.monotonic())
        self._take_over_from_tracker()

    def _tracker_has_target(self) -> bool:
        """Whether the tracker has a target (a tracker whose state publisher is gone has none)."""
        return self.tracker_state in TARGET_STATES and self.count_publishers(self.state_sub.topic_name) > 0

    def _take_over_from_tracker(self) -> None:
        """Stop the tracker when it has a target: manual input is forwarded once it is IDLE."""
        if not self._tracker_has_target():
            return
        if self._stopping_tracker is not None and not self._stopping_tracker.done():
            return
        if not self.tracker_stop.service_is_ready():
            self._warn(f'manual input not forwarded: the tracker is {self.tracker_state} and '
                       f'{self.tracker_stop.srv_name} is not offered')
            return
        self.get_logger().info(f'manual input while the tracker is {self.tracker_state}: stopping it first')
        self._stopping_tracker = self.tracker_stop.call_async(Trigger.Request())

    def _manual_now(self) -> Optional[Rates]:
        """Return the joint rates of the operator's input in force now, or None when there is none."""
        # The graph query in _tracker_has_target only when there is operator input to forward.
        if (self.manual is None and self.centre is None) or self._tracker_has_target():
            return None
        if self.manual is not None:
            rates, stamp, arrival = self.manual
            age = command_age(stamp, self.get_clock().now().nanoseconds * 1e-9, arrival, time.monotonic())
            if age <= self.values['manual_timeout_s']:
                return rates[0] * self.values['pan_sign'], rates[1] * self.values['tilt_sign'], rates[2]
            self.manual = None
        if self.centre is not None:
            outputs = self._centre_outputs()
            if outputs is not None:
                return (*joint_velocities(*outputs, self.values['pan_sign'], self.values['tilt_sign']), 0.0)
            self.centre = None
        return None

    def _centre_outputs(self) -> Optional[Tuple[float, float]]:
        latest = self.law.head_poses.latest()
        now = self.get_clock().now().nanoseconds * 1e-9
        if latest is None or now - latest[0] > POSE_MAX_AGE_S:
            self._warn('click-to-centre stopped: joint_states stopped coming')
            return None
        return self.centre.rates(latest[1:], time.monotonic())

    def _step(self) -> None:
        now = time.monotonic()
        manual = self._manual_now()
        if manual is not None:
            self._publish(*manual)
            self.active = True
            return
        if self.detection is None or self._detection_age() > self.values['timeout_s'] \
                or self._awaiting_camera_info(now):
            self._stop()
            return
        bbox = self.detection.bbox
        box = (bbox.center.position.x - bbox.size_x / 2, bbox.center.position.y - bbox.size_y / 2,
               bbox.size_x, bbox.size_y)
        pan, tilt, zoom = self.law.step(box, self._detection_age(), self._fresh_seen(), now,
                                        self._intrinsics())
        self._publish(*joint_velocities(pan, tilt, self.values['pan_sign'], self.values['tilt_sign']), zoom)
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
