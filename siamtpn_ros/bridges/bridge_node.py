"""What both bridge nodes share: parameters, the `cmd` subscription, the shaper and `joint_states`."""
import math
import time
from typing import Dict, List, Optional

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from sensor_msgs.msg import JointState

from .head_command import (CommandError, CommandShaper, joint_positions, rates_from_joint_command,
                           ShapingLimits)

COMMON_DEFAULTS: Dict[str, object] = {
    'pan_joint': 'pan_joint', 'tilt_joint': 'tilt_joint', 'zoom_joint': 'zoom_joint',
    'pan_sign': 1.0, 'tilt_sign': 1.0,
    'max_rate_hz': 10.0, 'deadband_rad_s': 0.01, 'zoom_deadband': 0.02, 'timeout_s': 0.5, 'resend_s': 1.0,
    'retry_s': 2.0,
}
STEP_HZ = 50.0            # how often the node looks at the link and the shaper
WARN_EVERY_S = 5.0        # repeated complaints about the same thing are throttled to this


def limits_from(values: dict) -> ShapingLimits:
    """Return the shaping limits named by the parameters."""
    return ShapingLimits(max_rate_hz=values['max_rate_hz'], deadband_rad_s=values['deadband_rad_s'],
                         zoom_deadband=values['zoom_deadband'], timeout_s=values['timeout_s'],
                         resend_s=values['resend_s'])


def common_problems(values: dict) -> List[str]:
    """Every reason the shared parameters are unusable."""
    out = limits_from(values).problems()
    if values['pan_sign'] not in (-1.0, 1.0) or values['tilt_sign'] not in (-1.0, 1.0):
        out.append('pan_sign and tilt_sign must be 1.0 or -1.0')
    if not values['retry_s'] > 0 or not math.isfinite(values['retry_s']):
        out.append('retry_s must be > 0')
    return out


class BridgeNode(Node):
    """A node that forwards `cmd` (controller JointState velocities) to a head and publishes its pose.

    Subclasses implement `step(now)`, called at STEP_HZ, and validate their own parameters.
    """

    def __init__(self, name: str, defaults: Dict[str, object], descriptions: Dict[str, str]) -> None:
        super().__init__(name)
        self.defaults = {**COMMON_DEFAULTS, **defaults}
        for key, default in self.defaults.items():
            text = descriptions.get(key, f'see docs/real_heads.md, {name}: {key}')
            self.declare_parameter(key, default, ParameterDescriptor(description=text, read_only=True))
        self.values = {key: self.get_parameter(key).value for key in self.defaults}
        reasons = common_problems(self.values) + self.problems(self.values)
        if reasons:
            raise ValueError('invalid parameters: ' + '; '.join(reasons))
        v = self.values
        self.joints = (v['pan_joint'], v['tilt_joint'], v['zoom_joint'])
        self.shaper = CommandShaper(limits_from(v))
        self._warned: Dict[str, float] = {}
        self.joint_pub = self.create_publisher(JointState, 'joint_states', 10)
        self.create_subscription(JointState, 'cmd', self._on_cmd, 10)
        self.timer = self.create_timer(1.0 / STEP_HZ, self._tick)

    def problems(self, values: dict) -> List[str]:
        """Reasons the node's own parameters are unusable (override)."""
        return []

    def step(self, now: float) -> None:
        """Drive the link (override)."""

    def _tick(self) -> None:
        try:
            self.step(time.monotonic())
        except Exception as exc:  # noqa: BLE001 (a protocol library's surprise must not end the node)
            self.warn_throttled('step', f'unexpected error, carrying on: {type(exc).__name__}: {exc}')

    def _on_cmd(self, msg: JointState) -> None:
        try:
            rates = rates_from_joint_command(msg.name, msg.velocity, self.joints, self.values['pan_sign'],
                                             self.values['tilt_sign'])
        except CommandError as exc:
            self.warn_throttled('cmd', f'command refused: {exc}')
            return
        self.shaper.command(rates, time.monotonic())

    def warn_throttled(self, key: str, text: str) -> None:
        """Log a warning, at most once per WARN_EVERY_S for the same `key`."""
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= WARN_EVERY_S:
            self._warned[key] = now
            self.get_logger().warning(text)

    def publish_pose(self, pan: float, tilt: float, zoom: Optional[float] = None) -> None:
        """Publish a REP 103 head pose as `joint_states`, in the command's joint convention."""
        pan_joint, tilt_joint = joint_positions(pan, tilt, self.values['pan_sign'], self.values['tilt_sign'])
        names, positions = [self.joints[0], self.joints[1]], [float(pan_joint), float(tilt_joint)]
        if zoom is not None:
            names.append(self.joints[2])
            positions.append(float(zoom))
        msg = JointState(name=names, position=positions)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.joint_pub.publish(msg)
