"""The robust mode through the nodes, over DDS.

tracker_node's state changes and ego-motion, and ptz_controller_node holding the head while the
tracker is not sure.
"""
import asyncio
import time
from typing import Callable, Iterator, List, Tuple

import pytest
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import String
from vision_msgs.msg import Detection2D

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from robust_scenes import scene, view
from ros_harness import Client
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.robust import RobustTracker
from siamtpn_ros.ptz.ptz_scene import HeadState, PtzWorld
from tracker_harness import encode, expected_centre_size

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


@launch_pytest.fixture(scope='module')
def robust_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    tracker = launch_helpers.LaunchedNode(
        'tracker_node', {'backend': 'torch', 'tracker_mode': 'robust', 'image_reliability': 'reliable',
                         'max_frame_age_ms': 0.0},
        remaps=[('image', '/test/image'), ('joint_states', '/test/joint_states'),
                ('camera_info', '/test/camera_info')])
    controller = launch_helpers.LaunchedNode(
        'ptz_controller_node', {'timeout_s': 5.0, 'rate_hz': 20.0},
        remaps=[('detection', '/hold_test/detection'), ('tracker_state', '/hold_test/state')])
    return launch_helpers.isolated(ros_env, tracker, controller)


pytestmark = pytest.mark.launch(fixture=robust_launch)


class RobustClient(launch_helpers.LaunchedTracker):
    """The tracker tests' client, plus the head's topics and the node's state."""

    def __init__(self, launched: launch_helpers.LaunchedNode) -> None:
        super().__init__(launched)
        node = self.client.node
        self.states: List[str] = []
        node.create_subscription(String, '/tracker_node/state', lambda m: self.states.append(m.data), LATCHED)
        self.joints = node.create_publisher(JointState, '/test/joint_states', RELIABLE)
        self.info = node.create_publisher(CameraInfo, '/test/camera_info', RELIABLE)
        assert self.client.spin_until(lambda: self.joints.get_subscription_count() > 0
                                      and self.info.get_subscription_count() > 0, 30)

    def publish_head(self, pan: float, tilt: float, camera_view) -> Tuple[int, int]:
        """Publish the head's pose and the intrinsics stamped now; return the stamp (sec, nanosec).

        The frame taken at this pose carries the same stamp, as a camera's exposure and its head's
        joint sample do: the node's view of it is then this pose however late either arrives.
        """
        stamp = self.client.node.get_clock().now().to_msg()
        joints = JointState(name=['pan_joint', 'tilt_joint', 'zoom_joint'], position=[pan, tilt, 1.0])
        info = CameraInfo(width=640, height=360)
        info.k = [camera_view.fx, 0.0, camera_view.cx, 0.0, camera_view.fy, camera_view.cy, 0.0, 0.0, 1.0]
        joints.header.stamp = info.header.stamp = stamp
        self.joints.publish(joints)
        self.info.publish(info)
        for publisher in (self.joints, self.info):
            assert publisher.wait_for_all_acked(Duration(seconds=10)), 'the node did not take the head pose'
        self.client.spin_for(0.1)  # and its callback ran before the frame comes
        return stamp.sec, stamp.nanosec


@pytest.fixture(scope='module')
def robust_node(robust_launch: launch_helpers.LaunchFixture,
                event_loop: asyncio.AbstractEventLoop) -> Iterator[RobustClient]:
    node = launch_helpers.while_launch_runs(event_loop, RobustClient, robust_launch[1])
    yield node
    node.close()


def test_the_state_changes_are_published_and_boxes_equal_the_core_robust_tracker(robust_node):
    def target_at(i):
        return None if 12 <= i < 24 else ((150 + 4 * i, 180) if i < 12 else (480, 130))
    frames, boxes = scene(60, target_at)
    core = RobustTracker.from_checkpoint(str(DEFAULT_MODEL))
    robust_node.publish(encode(frames[0], 'rgb8'))
    ok, reason = robust_node.set_target(list(boxes[0]))
    assert ok, reason
    core.init(frames[0], boxes[0])
    for frame in frames[1:]:
        timing = robust_node.publish(encode(frame, 'rgb8'))
        expected = core.track(frame)
        assert timing['state'] == expected.state.value
        assert timing['lost_frames'] == '0'  # lockstep on a reliable topic: nothing lost in transport
        if expected.state.value == 'TRACKING':
            assert robust_node.last_box() == expected_centre_size(expected.box_xywh)

    def changes() -> List[str]:
        return [s for i, s in enumerate(robust_node.states) if i == 0 or s != robust_node.states[i - 1]]

    def found_again() -> bool:  # lost, then found again, and the last frame's state reached ~/state
        seen = changes()
        return 'LOST' in seen and seen[-1] == 'TRACKING' and seen.index('LOST') < len(seen) - 1
    assert robust_node.client.spin_until(found_again, 30), f'~/state {changes()}: LOST then TRACKING expected'


def test_the_head_motion_moves_the_search_as_the_core_tracker_with_the_same_views(robust_node):
    world = PtzWorld(seed=2, distractors=0, target_speed=0.01)
    azimuth, elevation, _ = world.target_direction(0.0)
    poses = [(azimuth + 0.25 * (i % 2), -elevation) for i in range(12)]
    rendered = [world.render(HeadState(pan=p, tilt=t), 0.0) for p, t in poses]
    views = [view(p, t) for p, t in poses]
    core = RobustTracker.from_checkpoint(str(DEFAULT_MODEL))
    stamp = robust_node.publish_head(*poses[0], views[0])
    robust_node.publish(encode(rendered[0].image, 'rgb8'), stamp=stamp)
    ok, reason = robust_node.set_target(list(rendered[0].box_xywh))
    assert ok, reason
    core.init(rendered[0].image, rendered[0].box_xywh)
    for i in range(1, len(poses)):
        stamp = robust_node.publish_head(*poses[i], views[i])
        timing = robust_node.publish(encode(rendered[i].image, 'rgb8'), stamp=stamp)
        expected = core.track(rendered[i].image, camera_motion=(views[i - 1], views[i]))
        assert timing['state'] == 'TRACKING' == expected.state.value
        assert robust_node.last_box() == pytest.approx(expected_centre_size(expected.box_xywh), abs=1e-9)


class HoldClient:
    """Stands in for tracker_node towards the controller: detections and states on test topics."""

    def __init__(self) -> None:
        self.client = Client('hold_test_client')
        node = self.client.node
        self.commands: List[JointState] = []
        node.create_subscription(JointState, '/ptz_controller_node/cmd', self.commands.append, RELIABLE)
        self.detections = node.create_publisher(Detection2D, '/hold_test/detection', RELIABLE)
        self.states = node.create_publisher(String, '/hold_test/state', LATCHED)
        assert self.client.spin_until(lambda: self.detections.get_subscription_count() > 0
                                      and self.states.get_subscription_count() > 0, 30)

    def detect_for(self, seconds: float) -> None:
        """Publish a detection right of the centre every 50 ms."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._detect()

    def detect_until(self, condition: Callable[[], bool], timeout: float = 15.0) -> bool:
        """Publish detections as `detect_for` does until `condition()` holds; whether it did."""
        end = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > end:
                return False
            self._detect()
        return True

    def turning_right(self) -> bool:
        """Whether the last command turns the head right, towards the detections."""
        return bool(self.commands) and self.commands[-1].velocity[0] < -0.1

    def _detect(self) -> None:
        msg = Detection2D()
        msg.header.stamp = self.client.node.get_clock().now().to_msg()
        msg.bbox.center.position.x, msg.bbox.center.position.y = 1100.0, 360.0
        msg.bbox.size_x = msg.bbox.size_y = 100.0
        self.detections.publish(msg)
        self.client.spin_for(0.05)


@pytest.fixture(scope='module')
def hold_client(robust_launch: launch_helpers.LaunchFixture,
                event_loop: asyncio.AbstractEventLoop) -> Iterator[HoldClient]:
    client = launch_helpers.while_launch_runs(event_loop, HoldClient)
    yield client
    client.client.close()


def test_the_controller_holds_the_head_while_the_tracker_is_not_sure(hold_client):
    hold_client.states.publish(String(data='TRACKING'))
    assert hold_client.detect_until(hold_client.turning_right)  # towards the target
    commands = hold_client.commands
    hold_client.states.publish(String(data='UNCERTAIN'))
    assert hold_client.client.spin_until(lambda: list(commands[-1].velocity) == [0.0, 0.0, 0.0], 15)
    held = len(commands)
    hold_client.detect_for(1.0)  # boxes keep coming (the timeout is 5 s), but the state says hold
    assert len(commands) == held
    hold_client.states.publish(String(data='TRACKING'))
    assert hold_client.detect_until(lambda: len(commands) > held and hold_client.turning_right())


@pytest.mark.launch(fixture=robust_launch, shutdown=True)
def test_both_nodes_exit_with_code_zero_on_sigint(robust_launch):
    for node in robust_launch[1:]:
        node.assert_stopped_on_sigint()
