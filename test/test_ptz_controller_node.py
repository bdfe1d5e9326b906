"""ptz_controller_node launched for the module (launch_pytest), over DDS: signs, timeout, refusals."""
import asyncio
import time
from typing import Iterator, List, Tuple

import pytest
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from vision_msgs.msg import Detection2D

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from ros_harness import Client, detection_at


@launch_pytest.fixture(scope='module')
def controller_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    node = launch_helpers.LaunchedNode('ptz_controller_node', {'timeout_s': 0.3, 'rate_hz': 20.0},
                                       remaps=[('detection', '/ptz_test/detection')])
    return launch_helpers.isolated(ros_env, node)


pytestmark = pytest.mark.launch(fixture=controller_launch)


def _still(client: Client, commands: List[JointState]) -> None:
    """Wait until the controller is still (nothing commanded yet, or its stop: one zero command); clear.

    An earlier test's commands still on their way come before that stop (one reliable writer), so
    none of them is taken for the next test's.
    """
    def stopped() -> bool:
        return not commands or not any(commands[-1].velocity)
    assert client.spin_until(stopped, 10), f'no stop in 10 s after the last detection {commands[-1].velocity}'
    commands.clear()


def _connected_client(node: launch_helpers.LaunchedNode) -> Tuple[Client, Publisher, List[JointState]]:
    client = Client('ptz_test_client')
    commands = []
    reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    client.node.create_subscription(JointState, '/ptz_controller_node/cmd', commands.append, reliable)
    publisher = client.node.create_publisher(Detection2D, '/ptz_test/detection', reliable)
    assert client.spin_until(lambda: publisher.get_subscription_count() > 0, 60), node.output()
    return client, publisher, commands


@pytest.fixture(scope='module')
def controller(controller_launch: launch_helpers.LaunchFixture,
               event_loop: asyncio.AbstractEventLoop) -> Iterator[Tuple[Client, Publisher, List[JointState]]]:
    client, publisher, commands = launch_helpers.while_launch_runs(event_loop, _connected_client,
                                                                   controller_launch[1])
    yield client, publisher, commands
    client.close()


@pytest.mark.launch(fixture=controller_launch, shutdown=True)
def test_node_exits_with_code_zero_on_sigint(controller_launch):
    controller_launch[1].assert_stopped_on_sigint()


@pytest.mark.parametrize('u, v, pan_sign, tilt_sign', [(1100, 360, -1, 0), (200, 360, 1, 0),
                                                       (640, 650, 0, 1), (640, 60, 0, -1)])
def test_node_command_signs_follow_rep103(controller, u, v, pan_sign, tilt_sign):
    client, publisher, commands = controller
    _still(client, commands)

    def active() -> list:
        return [c for c in commands if any(c.velocity)]
    deadline = time.monotonic() + 15.0  # at 20 Hz this takes 0.15 s; a loaded machine may take longer
    while len(active()) < 3 and time.monotonic() < deadline:
        publisher.publish(detection_at(u, v, client.node))
        client.spin_for(0.05)
    moving = active()
    assert moving, 'no command while detections arrive'
    last = moving[-1]
    pan, tilt, _ = last.velocity
    assert list(last.name) == ['pan_joint', 'tilt_joint', 'zoom_joint']
    assert (pan > 0) - (pan < 0) == pan_sign and (tilt > 0) - (tilt < 0) == tilt_sign
    assert all(abs(c.velocity[0]) <= 1.5 and abs(c.velocity[1]) <= 1.5 for c in commands)


def test_node_stops_within_timeout_then_is_silent(controller):
    client, publisher, commands = controller
    for _ in range(10):
        publisher.publish(detection_at(1000, 500, client.node))
        client.spin_for(0.05)
    commands.clear()
    client.spin_for(1.5)
    assert commands, 'no zero command after detections stopped'
    assert list(commands[-1].velocity) == [0.0, 0.0, 0.0]
    assert len(commands) <= 0.3 * 20 + 2, f'{len(commands)} commands after the stop: not silent'
    zeros = [c for c in commands if not any(c.velocity)]
    assert len(zeros) == 1


def test_node_ignores_stale_detections(controller):
    client, publisher, commands = controller
    _still(client, commands)
    for _ in range(10):
        stale = detection_at(1100, 600, client.node)
        stale.header.stamp.sec -= 1  # a second old, timeout_s is 0.3
        publisher.publish(stale)
        client.spin_for(0.05)
    assert not [c for c in commands if any(c.velocity)], 'acted on a detection older than timeout_s'


def test_node_at_an_end_stop_keeps_a_steady_command_when_joint_states_say_the_head_is_held(controller):
    """The head reports the same pose while the target stays below the centre (a tilt end stop).

    From its own commands alone the node would take the unmoved target for one moving at the
    commanded rate and ramp the feedforward to max_rate (1.5) within about a second.
    """
    client, publisher, commands = controller
    joints = client.node.create_publisher(JointState, '/joint_states', 10)
    try:
        _still(client, commands)
        for _ in range(80):  # 4 s at 20 Hz
            pose = JointState(name=['pan_joint', 'tilt_joint', 'zoom_joint'], position=[0.2, -0.3, 1.0])
            pose.header.stamp = client.node.get_clock().now().to_msg()
            joints.publish(pose)
            publisher.publish(detection_at(640, 500, client.node))  # 0.125 rad below the centre
            client.spin_for(0.05)
    finally:
        client.node.destroy_publisher(joints)
    tilts = [c.velocity[1] for c in commands if any(c.velocity)]
    assert len(tilts) > 40
    # kp 4 on 0.125 rad plus at most ki * integral_limit, less the latency compensation: 0.4-0.55 rad/s.
    assert max(tilts) < 0.65, tilts
    assert sorted(tilts[-20:])[10] > 0.25, tilts[-20:]  # still pushing: the P term is not suppressed


def test_node_refuses_bad_parameters(controller):
    client, _, _ = controller
    result = client.set_parameters('ptz_controller_node', {'max_rate': -1.0})[0]
    assert not result.successful and 'max_rate' in result.reason
    result = client.set_parameters('ptz_controller_node', {'kp': 'fast'})[0]
    assert not result.successful
    result = client.set_parameters('ptz_controller_node', {'feedforward': 3.0})[0]
    assert not result.successful and 'feedforward' in result.reason
    assert client.set_parameters('ptz_controller_node', {'kp': 1.5})[0].successful
