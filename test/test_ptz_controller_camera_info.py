"""ptz_controller_node waits for the camera's CameraInfo before it acts on a detection (launched, over DDS).

Until the first CameraInfo the parameters' camera (1280 x 720 by default) stands in: it would put a
640 x 360 camera's centre far off and send the head away, so the first detection waits for it (a
camera started beside the controller may take seconds to be discovered), at most CAMERA_INFO_WAIT_S.
"""
import asyncio
import math
import time
from typing import Iterator, List, Tuple

import pytest
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, JointState
from vision_msgs.msg import Detection2D

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from ros_harness import Client, detection_at
from siamtpn_ros.common.messages import seconds_of
from siamtpn_ros.ptz.ptz_controller_node import CAMERA_INFO_WAIT_S

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
NAMES = ('camera_controller', 'silent_camera_controller')


def _remaps(name: str) -> List[Tuple[str, str]]:
    return [('detection', f'/{name}/test_detection'), ('camera_info', f'/{name}/test_camera_info')]


@launch_pytest.fixture(scope='module')
def controllers_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    nodes = [launch_helpers.LaunchedNode('ptz_controller_node', {'rate_hz': 20.0, 'timeout_s': 0.5},
                                         remaps=_remaps(name), name=name) for name in NAMES]
    return launch_helpers.isolated(ros_env, *nodes)


pytestmark = pytest.mark.launch(fixture=controllers_launch)


class Camera:
    """A test-side camera: a CameraInfo writer (it sends only when told) and detections for one controller."""

    def __init__(self, name: str) -> None:
        self.client = Client(f'{name}_test_client')
        node = self.client.node
        self.commands: List[JointState] = []
        self.command_topic = f'/{name}/cmd'
        node.create_subscription(JointState, self.command_topic, self.commands.append, RELIABLE)
        self.info: Publisher = node.create_publisher(CameraInfo, f'/{name}/test_camera_info', RELIABLE)
        self.detections: Publisher = node.create_publisher(Detection2D, f'/{name}/test_detection', RELIABLE)
        assert self.client.spin_until(self._wired, 60), f'{name} did not connect'

    def _wired(self) -> bool:
        return (self.info.get_subscription_count() > 0 and self.detections.get_subscription_count() > 0
                and self.client.node.count_publishers(self.command_topic) > 0)

    def detect(self, u: float, v: float, seconds: float, with_info: bool = False) -> None:
        """Send a 100 px box centred at (u, v) at 20 Hz for `seconds` (with the 640 x 360 camera's info)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if with_info:
                self.info.publish(camera_info_640x360())
            self.detections.publish(detection_at(u, v, self.client.node))
            self.client.spin_for(0.05)

    def moving(self) -> List[JointState]:
        return [c for c in self.commands if any(c.velocity)]


def camera_info_640x360() -> CameraInfo:
    """A pinhole camera of 60° horizontal field of view, 640 x 360."""
    f = 320.0 / math.tan(math.radians(30.0))
    info = CameraInfo(width=640, height=360)
    info.k = [f, 0.0, 320.0, 0.0, f, 180.0, 0.0, 0.0, 1.0]
    return info


@pytest.fixture(scope='module')
def cameras(controllers_launch: launch_helpers.LaunchFixture,
            event_loop: asyncio.AbstractEventLoop) -> Iterator[dict]:
    made = {name: launch_helpers.while_launch_runs(event_loop, Camera, name) for name in NAMES}
    yield made
    for camera in made.values():
        camera.client.close()


def test_detections_are_held_until_the_camera_info_comes_then_centred_with_it(
        cameras, controllers_launch):
    camera = cameras['camera_controller']
    node = controllers_launch[1]
    camera.detect(320, 180, seconds=1.0)   # the centre of 640 x 360; up and left of 1280 x 720's
    assert not camera.moving(), 'acted on detections with the parameters\' camera while CameraInfo was due'
    assert 'holding detections until the first CameraInfo on /camera_controller/test_camera_info' \
        in node.output()
    camera.detect(320, 180, seconds=0.5, with_info=True)
    assert all(abs(v) < 0.05 for c in camera.commands for v in c.velocity[:2]), camera.commands[-1]
    camera.commands.clear()
    # Right of the centre for this camera, left of the parameters' camera's (640): pan right, negative.
    deadline = time.monotonic() + 15.0
    while len(camera.moving()) < 3 and time.monotonic() < deadline:
        camera.detect(560, 180, seconds=0.1, with_info=True)
    assert camera.moving(), 'no command for a target off the centre'
    assert camera.moving()[-1].velocity[0] < 0, camera.moving()[-1].velocity


def test_without_camera_info_the_parameters_camera_is_used_after_the_wait(
        cameras, controllers_launch):
    camera = cameras['silent_camera_controller']
    node = controllers_launch[2]
    first = time.time()
    deadline = time.monotonic() + CAMERA_INFO_WAIT_S + 15.0
    while len(camera.moving()) < 3 and time.monotonic() < deadline:
        camera.detect(1100, 360, seconds=0.1)   # right of 1280 x 720's centre
    assert camera.moving(), 'never fell back to the parameters\' camera'
    moved_after = seconds_of(camera.moving()[0].header) - first
    assert moved_after >= CAMERA_INFO_WAIT_S, f'acted {moved_after:.2f} s after the first detection'
    assert camera.moving()[-1].velocity[0] < 0
    assert f'no CameraInfo on /silent_camera_controller/test_camera_info within {CAMERA_INFO_WAIT_S:.1f} s' \
        in node.output()
