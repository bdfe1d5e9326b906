"""Detection2D and Image round trip through a second process (a launched echo node) over DDS, unchanged."""
import sys
import time

import numpy as np
import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection2D, ObjectHypothesisWithPose

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from conftest import ROOT
from launch_helpers import LaunchedNode


@launch_pytest.fixture
def echo_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    echo = LaunchedNode('echo_node', cmd=[sys.executable, str(ROOT / 'test' / 'helpers' / 'echo_node.py')])
    return launch_helpers.isolated(ros_env, echo)


@pytest.mark.launch(fixture=echo_launch)
def test_detection_and_image_round_trip_between_processes(echo_launch) -> None:
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('roundtrip_test', context=context)
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        got = {}
        node.create_subscription(Detection2D, 'pong/detection', lambda m: got.setdefault('det', m), qos)
        node.create_subscription(Image, 'pong/image', lambda m: got.setdefault('img', m), qos)
        det_pub = node.create_publisher(Detection2D, 'ping/detection', qos)
        img_pub = node.create_publisher(Image, 'ping/image', qos)
        det = Detection2D(id='target-7')
        det.header.frame_id = 'camera'
        det.header.stamp.sec = 1234
        det.bbox.center.position.x, det.bbox.center.position.y = 320.5, 240.25
        det.bbox.size_x, det.bbox.size_y = 40.0, 80.0
        hyp = ObjectHypothesisWithPose()
        hyp.hypothesis.class_id, hyp.hypothesis.score = 'person', 0.875
        det.results.append(hyp)
        pixels = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
        img = Image(height=480, width=640, encoding='bgr8', step=640 * 3, data=pixels.tobytes())
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 30
        while len(got) < 2 and time.monotonic() < deadline:
            det_pub.publish(det)
            img_pub.publish(img)
            executor.spin_once(timeout_sec=0.2)
        assert 'det' in got and 'img' in got, f'echo did not answer in 30 s (got {sorted(got)})'
        assert got['det'] == det
        echoed = np.frombuffer(bytes(got['img'].data), np.uint8).reshape(480, 640, 3)
        assert np.array_equal(echoed, pixels) and got['img'].encoding == 'bgr8'
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    yield
    echo_launch[1].assert_stopped_on_sigint()
