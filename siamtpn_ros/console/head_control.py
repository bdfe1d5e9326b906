"""The console's side of manual head control: the head's pose from joint_states, the operator's commands out.

Commands go to ptz_controller_node, the head's one commander: held pushes as rates on
`<controller>/manual` (the velocity form of its `~/cmd`, stamped when the page's request came), clicks as
pixels on `<controller>/centre` (stamped with the clicked frame). Pan and tilt rates are the
`manual_rate_deg_s` at zoom 1 divided by the measured zoom, so the picture moves as fast at every zoom.
"""
import math
import threading
import time
from typing import Optional, Sequence, Tuple

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from .web_server import Unavailable

COMMAND_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
POSE_STALE_S = 2.0   # a pose older than this is shown as unknown
LIVE_S = 5.0         # after the last command, a closed page still sends a release


class HeadControl:
    """Thread-safe: the pose is written by the ROS callback, commands come from the web server's thread."""

    def __init__(self, node: Node, controller: str, joints: Sequence[str], rate_deg_s: float,
                 zoom_rate: float) -> None:
        self._node, self._joints = node, list(joints)
        self._rate, self._zoom_rate = math.radians(rate_deg_s), zoom_rate
        self.manual_pub = node.create_publisher(JointState, f'{controller}/manual', COMMAND_QOS)
        self.centre_pub = node.create_publisher(PointStamped, f'{controller}/centre', COMMAND_QOS)
        self._controller = controller
        node.create_subscription(JointState, 'joint_states', self._on_joint_states, 10)
        self._lock = threading.Lock()
        self._pose: Optional[Tuple[float, float, float, float]] = None  # pan, tilt, zoom, arrival
        self._last_command = -math.inf

    def _on_joint_states(self, msg: JointState) -> None:
        names = list(msg.name)
        if not all(joint in names for joint in self._joints) or len(msg.position) != len(names):
            return
        pan, tilt, zoom = (float(msg.position[names.index(joint)]) for joint in self._joints)
        if all(math.isfinite(v) for v in (pan, tilt, zoom)):
            with self._lock:
                self._pose = (pan, tilt, zoom, time.monotonic())

    def pose(self) -> Optional[dict]:
        """Return the measured pose for the page (pan, tilt in degrees, REP 103; zoom), None if unknown."""
        with self._lock:
            pose = self._pose
        if pose is None or time.monotonic() - pose[3] > POSE_STALE_S:
            return None
        return {'pan_deg': math.degrees(pose[0]), 'tilt_deg': math.degrees(pose[1]), 'zoom': pose[2]}

    def _check_listener(self, publisher) -> None:
        if publisher.get_subscription_count() == 0:
            raise Unavailable(f'nothing subscribes to {publisher.topic_name}: is {self._controller} running?')

    def send_manual(self, push: Tuple[float, float, float]) -> None:
        """Send the rates of a push (each axis in [-1, 1]); Unavailable when the controller is not there."""
        self._check_listener(self.manual_pub)
        pose = self.pose()
        zoom = pose['zoom'] if pose and pose['zoom'] >= 1.0 else 1.0
        rates = [push[0] * self._rate / zoom, push[1] * self._rate / zoom, push[2] * self._zoom_rate]
        self._publish_rates(rates)

    def send_centre(self, point: Tuple[float, float], stamp: Tuple[int, int], frame_id: str) -> None:
        """Ask for the pixel `point` of the frame of `stamp` to come to the centre."""
        self._check_listener(self.centre_pub)
        msg = PointStamped()
        msg.header.stamp, msg.header.frame_id = Time(sec=stamp[0], nanosec=stamp[1]), frame_id
        msg.point.x, msg.point.y = float(point[0]), float(point[1])
        self._last_command = time.monotonic()
        self.centre_pub.publish(msg)

    def release(self) -> None:
        """Stop any manual motion a page may have left running (its connection closed)."""
        if time.monotonic() - self._last_command < LIVE_S:
            self._publish_rates([0.0, 0.0, 0.0])

    def _publish_rates(self, rates: Sequence[float]) -> None:
        msg = JointState(name=self._joints, velocity=[float(v) for v in rates])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self._last_command = time.monotonic()
        self.manual_pub.publish(msg)
