"""The virtual PTZ camera: scene geometry and signs, head dynamics, and ptz_sim_node over DDS."""
import math

import numpy as np
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, JointState
from vision_msgs.msg import Detection2D

from ros_harness import Client, start_node, stop_node
from siamtpn_ros.ptz.ptz_scene import CameraModel, HeadLimits, HeadState, PtzHead, PtzWorld

RELIABLE = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope='module')
def world() -> PtzWorld:
    return PtzWorld(seed=4, camera=CameraModel(320, 180, 60.0), panorama_width=2048)


def _looking_at_target(world: PtzWorld, **change) -> HeadState:
    azimuth, elevation, _ = world.target_direction(0.0)
    state = HeadState(pan=azimuth, tilt=-elevation)
    for key, value in change.items():
        setattr(state, key, getattr(state, key) + value)
    return state


def _centre(box):
    return box[0] + box[2] / 2, box[1] + box[3] / 2


def test_target_straight_ahead_is_centred(world) -> None:
    rendered = world.render(_looking_at_target(world), 0.0)
    assert rendered.visible
    u, v = _centre(rendered.box_xywh)
    assert abs(u - 160) < 3 and abs(v - 90) < 3


def test_rep103_signs_pan_left_moves_target_right_tilt_down_moves_it_up(world) -> None:
    base = _centre(world.render(_looking_at_target(world), 0.0).box_xywh)
    panned = _centre(world.render(_looking_at_target(world, pan=0.1), 0.0).box_xywh)
    tilted = _centre(world.render(_looking_at_target(world, tilt=0.1), 0.0).box_xywh)
    fx = world.camera.intrinsics(1.0)[0]
    assert panned[0] - base[0] == pytest.approx(fx * math.tan(0.1), abs=2.0)
    assert base[1] - tilted[1] == pytest.approx(fx * math.tan(0.1), abs=2.0)


def test_zoom_scales_the_target_and_the_render_is_deterministic(world) -> None:
    wide = world.render(_looking_at_target(world), 0.0)
    tele = world.render(_looking_at_target(world, zoom=1.0), 0.0)  # zoom 2
    assert tele.box_xywh[2] == pytest.approx(2 * wide.box_xywh[2], rel=0.1)
    again = PtzWorld(seed=4, camera=CameraModel(320, 180, 60.0), panorama_width=2048)
    np.testing.assert_array_equal(again.render(_looking_at_target(again), 0.0).image, wide.image)


def test_head_follows_commands_with_lag_limits_and_timeout() -> None:
    head = PtzHead(HeadLimits(max_pan_rate=1.0, max_zoom_rate=5.0, lag_s=0.1, zoom_range=(1.0, 2.0),
                              command_timeout_s=0.5))
    head.set_command(5.0, 0.0, 10.0)
    head.step(0.05)
    assert 0 < head.state.pan_rate < 1.0           # first-order lag
    for _ in range(40):
        head.step(0.05)
        if head.command_age < 0.5:
            assert head.state.pan_rate <= 1.0 + 1e-12
    assert head.state.zoom == 2.0                 # zoom range
    assert abs(head.state.pan_rate) < 0.01        # commands stopped 1.5 s ago: the head stopped


def test_sim_node_publishes_consistent_topics(ros_env) -> None:
    # A near-still target: it is in view whenever discovery lets the first frames through.
    process = start_node('ptz_sim_node', ros_env, {'width': 320, 'height': 180, 'rate_hz': 10.0, 'seed': 2,
                                                   'target_speed': 0.02})
    client = Client('ptz_sim_test')
    got = {name: [] for name in ('image', 'info', 'joints', 'truth')}
    n = client.node
    n.create_subscription(Image, '/camera/image_raw', got['image'].append, RELIABLE)
    n.create_subscription(CameraInfo, '/camera/camera_info', got['info'].append, RELIABLE)
    n.create_subscription(JointState, '/joint_states', got['joints'].append, RELIABLE)
    n.create_subscription(Detection2D, '/groundtruth', got['truth'].append, RELIABLE)
    command = n.create_publisher(JointState, '/cmd', RELIABLE)
    try:
        ready = client.spin_until(lambda: len(got['truth']) >= 3 and len(got['image']) >= 3, 60)
        assert ready, stop_node(process)
        image = got['image'][-1]
        truth = [t for t in got['truth'] if t.header.stamp == image.header.stamp]
        assert image.encoding == 'rgb8' and (image.width, image.height) == (320, 180)
        assert truth and truth[0].results and truth[0].bbox.size_x > 0
        fx_before = got['info'][-1].k[0]
        assert fx_before == pytest.approx(160 / math.tan(math.radians(30)))
        zoom_in = JointState(name=['pan_joint', 'tilt_joint', 'zoom_joint'], velocity=[0.0, 0.0, 0.5])
        for _ in range(10):
            command.publish(zoom_in)
            client.spin_for(0.1)
        assert got['info'][-1].k[0] > 1.2 * fx_before
        assert got['joints'][-1].position[2] > 1.2 and got['joints'][-1].name[2] == 'zoom_joint'
    finally:
        client.close()
        assert stop_node(process) is not None
    assert process.returncode == 0
