"""ptz_controller_node's manual input over DDS: forwarding, the dead man, refusals, the tracker stopped first.

The controller is launched for the module with its tracker topics on a test namespace; this test plays
the console (on `~/manual` and `~/centre`), the head (`joint_states`) and the tracker (its latched state
and its stop service).
"""
import asyncio
import math
import time
from typing import Iterator, List

import pytest
from geometry_msgs.msg import PointStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from ros_harness import Client

JOINTS = ['pan_joint', 'tilt_joint', 'zoom_joint']
TIMEOUT_S = 0.3
RATE_HZ = 30.0
RELIABLE = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
FX = 640 / math.tan(math.radians(30))   # the controller's defaults: hfov_deg 60 over 1280x720


@launch_pytest.fixture(scope='module')
def manual_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    node = launch_helpers.LaunchedNode(
        'ptz_controller_node', {'rate_hz': RATE_HZ, 'manual_timeout_s': TIMEOUT_S},
        remaps=[('tracker_state', '/manual_test/state'), ('tracker_stop', '/manual_test/stop'),
                ('joint_states', '/manual_test/joint_states'), ('detection', '/manual_test/detection')])
    return launch_helpers.isolated(ros_env, node)


pytestmark = pytest.mark.launch(fixture=manual_launch)


class Operator(Client):
    """The console, the head and the tracker as the controller sees them."""

    def __init__(self) -> None:
        super().__init__('manual_test')
        node = self.node
        self.commands: List[JointState] = []
        self.arrivals: List[float] = []   # monotonic arrival of each command
        node.create_subscription(JointState, '/ptz_controller_node/cmd', self._on_command, RELIABLE)
        self.manual = node.create_publisher(JointState, '/ptz_controller_node/manual', RELIABLE)
        self.centre = node.create_publisher(PointStamped, '/ptz_controller_node/centre', RELIABLE)
        self.joints = node.create_publisher(JointState, '/manual_test/joint_states', RELIABLE)

    def _on_command(self, msg: JointState) -> None:
        self.commands.append(msg)
        self.arrivals.append(time.monotonic())

    def wait_for_controller(self) -> None:
        matched = (self.manual, self.centre, self.joints)
        assert self.spin_until(lambda: all(p.get_subscription_count() for p in matched), 60), \
            'ptz_controller_node never subscribed to ~/manual, ~/centre and joint_states'

    def now(self):
        return self.node.get_clock().now()

    def push(self, pan: float, tilt: float, zoom: float, age_s: float = 0.0, names=JOINTS) -> None:
        msg = JointState(name=list(names), velocity=[float(pan), float(tilt), float(zoom)])
        msg.header.stamp = (self.now() - _duration(age_s)).to_msg()
        self.manual.publish(msg)

    def hold(self, seconds: float, rates=(0.3, -0.1, 0.2), hz: float = 10.0) -> float:
        """Push `rates` at `hz` for `seconds`; return the monotonic time of the last push."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.push(*rates)
            last = time.monotonic()
            self.spin_for(1.0 / hz)
        return last

    def moving(self, since: int = 0) -> List[JointState]:
        return [c for c in self.commands[since:] if any(c.velocity)]

    def pose(self, pan: float, tilt: float) -> JointState:
        msg = JointState(name=JOINTS, position=[float(pan), float(tilt), 1.0])
        msg.header.stamp = self.now().to_msg()
        self.joints.publish(msg)
        return msg


def _duration(seconds: float):
    from rclpy.duration import Duration
    return Duration(nanoseconds=int(seconds * 1e9))


@pytest.fixture(scope='module')
def operator(manual_launch, event_loop: asyncio.AbstractEventLoop) -> Iterator[Operator]:
    def connected() -> Operator:
        client = Operator()
        client.wait_for_controller()
        return client
    client = launch_helpers.while_launch_runs(event_loop, connected)
    yield client
    client.close()


def _quiet(operator: Operator) -> int:
    """Release, and wait until the head is still; return the index of the next command.

    Still: nothing commanded yet, or the last command the controller's stop (one zero command).
    An earlier test's commands still on their way come before that stop (one reliable writer).
    """
    operator.push(0.0, 0.0, 0.0)

    def still() -> bool:
        return not operator.commands or not any(operator.commands[-1].velocity)
    assert operator.spin_until(still, 10), f'no stop 10 s after a release: {operator.commands[-1].velocity}'
    return len(operator.commands)


def test_a_held_rate_is_forwarded_in_rep103_signs_and_stops_within_the_timeout(operator):
    first = _quiet(operator)
    last_push = operator.hold(1.0)
    assert operator.spin_until(lambda: operator.commands[-1:] and not any(operator.commands[-1].velocity),
                               5), 'no zero command after the pushes stopped'
    moving = operator.moving(first)
    assert len(moving) >= 10, f'{len(moving)} commands in 1 s of pushes at {RATE_HZ:g} Hz'
    assert all(list(c.velocity) == pytest.approx([0.3, -0.1, 0.2]) and list(c.name) == JOINTS for c in moving)
    stopped = operator.arrivals[-1] - last_push
    assert stopped <= 0.5, f'the zero command came {stopped:.3f} s after the last push'
    operator.spin_for(1.0)
    assert not any(operator.commands[-1].velocity) and not operator.moving(len(operator.commands) - 1)
    zeros = [c for c in operator.commands[first:] if not any(c.velocity)]
    assert len(zeros) == 1, 'more than one zero command: not silent after the stop'


def test_a_release_stops_the_head_at_once(operator):
    first = _quiet(operator)
    operator.hold(0.5)
    operator.push(0.0, 0.0, 0.0)
    released = time.monotonic()
    assert operator.spin_until(lambda: not any(operator.commands[-1].velocity), 5)
    took = operator.arrivals[-1] - released
    assert took < 0.25, f'the release took {took:.3f} s to stop the head (the timeout is {TIMEOUT_S} s)'
    assert operator.moving(first), 'the held rate was never forwarded'


def test_a_manual_command_older_than_the_timeout_is_never_forwarded(operator):
    first = _quiet(operator)
    for _ in range(15):
        operator.push(0.3, 0.0, 0.0, age_s=TIMEOUT_S + 0.2)
        operator.spin_for(0.05)
    operator.spin_for(0.3)
    assert not operator.moving(first), 'forwarded a manual command older than manual_timeout_s'


@pytest.mark.parametrize('rates, names, reason', [
    ((float('nan'), 0.0, 0.0), JOINTS, 'finite'),
    ((2.0, 0.0, 0.0), JOINTS, 'out of range'),
    ((0.0, 0.0, 0.9), JOINTS, 'out of range'),
    ((0.3, 0.0, 0.0), ['pan', 'tilt', 'zoom'], 'expected velocities for exactly'),
])
def test_a_bad_manual_command_is_refused_with_its_reason_and_never_moves_the_head(
        operator, manual_launch, rates, names, reason):
    first = _quiet(operator)
    launched = manual_launch[1]

    def refused() -> bool:   # sent until refused: the controller's warnings are throttled to one in 2 s
        operator.push(*rates, names=names)
        return reason in launched.output()[len(before):]
    before = launched.output()
    assert operator.spin_until(refused, 10), launched.output()[-1500:]
    assert not operator.moving(first)
    assert launched.running()


def test_a_click_turns_the_head_towards_the_point_and_ends_at_it(operator, manual_launch):
    first = _quiet(operator)
    clicked = operator.pose(0.1, 0.0)   # a left-turned head; the clicked point 0.1 rad to the right
    operator.spin_for(0.1)
    operator.pose(0.1, 0.0)
    point = PointStamped(header=clicked.header)
    point.point.x, point.point.y = 640 + FX * math.tan(0.1), 360.0
    operator.centre.publish(point)
    assert operator.spin_until(lambda: operator.moving(first), 5), manual_launch[1].output()[-1500:]
    pan, tilt, zoom = operator.moving(first)[0].velocity
    assert pan == pytest.approx(-0.3, rel=0.05) and abs(tilt) < 0.01 and zoom == 0.0   # 3/s x 0.1 rad, right
    operator.pose(0.0, 0.0)   # the head reached it
    assert operator.spin_until(lambda: not any(operator.commands[-1].velocity), 5), 'the move never ended'

    before, launched = len(operator.commands), manual_launch[1]
    logged = launched.output()

    def refused() -> bool:   # sent until refused: the controller's warnings are throttled to one in 2 s
        outside = PointStamped(header=operator.pose(0.0, 0.0).header)
        outside.point.x, outside.point.y = 2000.0, 360.0
        operator.centre.publish(outside)
        return 'outside the 1280x720 image' in launched.output()[len(logged):]
    assert operator.spin_until(refused, 10), launched.output()[-1500:]
    assert not operator.moving(before)


def test_manual_input_while_tracking_stops_the_tracker_first(operator, manual_launch):
    first = _quiet(operator)
    state = operator.node.create_publisher(String, '/manual_test/state', LATCHED)
    calls: List[int] = []

    def on_stop(request, response):
        calls.append(len(operator.commands))
        state.publish(String(data='IDLE'))
        response.success, response.message = True, 'tracking stopped'
        return response
    service = operator.node.create_service(Trigger, '/manual_test/stop', on_stop)
    try:
        state.publish(String(data='TRACKING'))
        assert operator.spin_until(lambda: state.get_subscription_count() > 0, 30)
        assert state.wait_for_all_acked(_duration(10)), 'the controller never acknowledged the TRACKING state'
        operator.hold(1.5)
        assert calls, f'the tracker was never stopped:\n{manual_launch[1].output()[-1500:]}'
        moving = operator.moving(first)
        assert moving, 'the manual rate was never forwarded once the tracker was IDLE'
        assert operator.commands.index(moving[0]) >= calls[0], 'forwarded before the tracker was stopped'
        assert 'stopping it first' in manual_launch[1].output()
    finally:
        operator.node.destroy_service(service)
        operator.node.destroy_publisher(state)
