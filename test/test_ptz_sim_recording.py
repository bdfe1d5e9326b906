"""ptz_sim_node as the digital PTZ over a recording, launched (launch_pytest) and heard over DDS.

Waiting on the first frame, play, the end of the recording, the edge stop, a refused path. A module of
its own: in test_ptz_sim_node.py, after that module's module-scoped launch, these function-scoped
launches never started their process (launch_pytest, seen here).
"""
import math
import time

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from ros_harness import Client
from siamtpn_core.sequences import write_sequence
from siamtpn_ros.ptz.ptz_scene import CameraModel
from siamtpn_ros.ptz.sequence_loop import start_playback

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
FRAMES, STEP_PX = 20, 4.0  # the recording: a target moving STEP_PX to the right per frame


@pytest.fixture(scope='module')
def recording(tmp_path_factory):
    """A 640x360 recording of a target moving STEP_PX to the right per frame."""
    rng = np.random.default_rng(5)
    texture = np.kron(rng.integers(0, 256, (45, 80, 3), dtype=np.uint8), np.ones((8, 8, 1), np.uint8))
    boxes = [(280.0 + STEP_PX * i, 160.0, 40.0, 40.0) for i in range(FRAMES)]
    return write_sequence(tmp_path_factory.mktemp('recording') / 'seq', [texture] * FRAMES, boxes, '.png')


def _command_until(client: Client, publisher, velocity, done, timeout: float = 30.0) -> bool:
    """Command `velocity` every 0.1 s until `done()`; whether it came (the simulator ticks at its pace)."""
    deadline = time.monotonic() + timeout
    while not done():
        if time.monotonic() > deadline:
            return False
        publisher.publish(JointState(name=['pan_joint', 'tilt_joint', 'zoom_joint'], velocity=velocity))
        client.spin_for(0.1)
    return True


@launch_pytest.fixture
def sim_on_recording(ros_env: dict, recording) -> launch_helpers.LaunchFixture:
    parameters = {'sequence': str(recording), 'width': 320, 'height': 180, 'rate_hz': 10.0,
                  'sequence_fps': 10.0}
    return launch_helpers.isolated(ros_env, launch_helpers.LaunchedNode('ptz_sim_node', parameters))


@pytest.mark.launch(fixture=sim_on_recording)
def test_sim_node_shows_the_window_waits_for_play_then_plays_and_stops_at_edges(sim_on_recording) -> None:
    launched = sim_on_recording[1]
    client = Client('ptz_video_test')
    got = client.listen_to_simulator(RELIABLE)
    publisher = client.node.create_publisher(JointState, '/cmd', RELIABLE)
    try:
        assert client.spin_until(lambda: len(got['truth']) >= 4 and got['info'], 60), launched.output()
        image, info = got['image'][-1], got['info'][-1]
        assert (image.width, image.height, info.width, info.height) == (320, 180, 320, 180)
        assert info.k[0] == pytest.approx(CameraModel(320, 180, 60.0).intrinsics(1.0)[0])
        # Waiting on the first frame, the head looking at the target: the same centred box every frame.
        waiting = [(t.bbox.center.position.x, t.bbox.center.position.y, t.bbox.size_x) for t in got['truth']]
        assert all(w == pytest.approx((160.0, 90.0, 40.0)) for w in waiting)
        assert all(t.results for t in got['truth'])
        got['truth'].clear()
        assert start_playback(client).startswith('playing from camera frame')   # the operator's "play"
        assert start_playback(client) == 'already playing'
        last_x = 160.0 + STEP_PX * (FRAMES - 1)

        def held_last_frame() -> bool:
            xs = [t.bbox.center.position.x for t in got['truth'][-3:]]
            return len(xs) == 3 and xs == pytest.approx([last_x] * 3)
        assert client.spin_until(held_last_frame, 30)   # a still head: the recording plays to its end
        xs = [t.bbox.center.position.x for t in got['truth']]
        steps = np.round(np.diff(xs), 6)   # one frame per camera frame: STEP_PX, or 0 while held
        assert set(steps) == {0.0, STEP_PX} and np.sum(steps == STEP_PX) == FRAMES - 1
        edge = -math.tan(math.radians(30.0))   # the window's centre at u = 480 of 640: -160 / f, f = 277
        at_edge = len(got['joints'])

        def pushed_at_the_edge() -> bool:   # a few frames of commands past the edge
            pans = [j.position[0] for j in got['joints'][at_edge:]]
            return sum(p == pytest.approx(edge, abs=1e-9) for p in pans) >= 5
        assert _command_until(client, publisher, [-1.5, 0.0, 0.0], pushed_at_the_edge)  # pan right
        pans = [j.position[0] for j in got['joints']]
        assert min(pans) >= edge - 1e-9 and pans[-1] == pytest.approx(edge, abs=1e-9)
        assert got['joints'][-1].velocity[0] == 0.0
    finally:
        client.close()
    yield
    launched.assert_stopped_on_sigint()


@launch_pytest.fixture
def sim_on_missing_recording(ros_env: dict, tmp_path) -> launch_helpers.LaunchFixture:
    node = launch_helpers.LaunchedNode('ptz_sim_node', {'sequence': str(tmp_path / 'no_such_sequence')})
    return launch_helpers.isolated(ros_env, node)


@pytest.mark.launch(fixture=sim_on_missing_recording)
def test_sim_node_refuses_an_unusable_recording_with_its_path(sim_on_missing_recording, tmp_path) -> None:
    launched = sim_on_missing_recording[1]
    code = launched.wait_for_exit(30)
    yield  # launch has taken in all of the process's output once it has shut down
    assert code is not None and code != 0, launched.output()
    assert str(tmp_path / 'no_such_sequence') in launched.output()
