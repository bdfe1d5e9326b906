"""ptz_sim_node launched (launch_pytest) and heard over DDS: image, camera info, joints and truth agree."""
import math
import time

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from ros_harness import Client

RELIABLE = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)


@launch_pytest.fixture(scope='module')
def sim_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    # A near-still target: it is in view whenever discovery lets the first frames through.
    parameters = {'width': 320, 'height': 180, 'rate_hz': 10.0, 'seed': 2, 'target_speed': 0.02}
    node = launch_helpers.LaunchedNode('ptz_sim_node', parameters)
    return launch_helpers.isolated(ros_env, node)


@pytest.mark.launch(fixture=sim_launch)
def test_sim_node_publishes_consistent_topics(sim_launch) -> None:
    client = Client('ptz_sim_test')
    got = client.listen_to_simulator(RELIABLE)
    command = client.node.create_publisher(JointState, '/cmd', RELIABLE)
    try:
        def truth_of_the_last_image() -> bool:   # an image comes before its truth
            return len(got['image']) >= 3 and any(t.header.stamp == got['image'][-1].header.stamp
                                                  for t in got['truth'])
        ready = client.spin_until(truth_of_the_last_image, 60)
        assert ready, sim_launch[1].output()
        image = got['image'][-1]
        truth = [t for t in got['truth'] if t.header.stamp == image.header.stamp]
        assert image.encoding == 'rgb8' and (image.width, image.height) == (320, 180)
        assert truth and truth[0].results and truth[0].bbox.size_x > 0
        fx_before = got['info'][-1].k[0]
        assert fx_before == pytest.approx(160 / math.tan(math.radians(30)))
        zoom_in = JointState(name=['pan_joint', 'tilt_joint', 'zoom_joint'], velocity=[0.0, 0.0, 0.5])
        deadline = time.monotonic() + 30.0   # 0.5 s of simulated time at 0.5 / s; the simulator's pace

        def zoomed() -> bool:
            return got['info'][-1].k[0] > 1.2 * fx_before and got['joints'][-1].position[2] > 1.2
        while not zoomed() and time.monotonic() < deadline:
            command.publish(zoom_in)
            client.spin_for(0.1)
        assert got['info'][-1].k[0] > 1.2 * fx_before
        assert got['joints'][-1].position[2] > 1.2 and got['joints'][-1].name[2] == 'zoom_joint'
    finally:
        client.close()


@pytest.mark.launch(fixture=sim_launch, shutdown=True)
def test_sim_node_exits_with_code_zero_on_sigint(sim_launch) -> None:
    sim_launch[1].assert_stopped_on_sigint()
