"""tracker_node launched once for the module (launch_pytest), driven over DDS: boxes equal siamtpn_core's."""
import asyncio
import pathlib
import re
import time
from typing import Iterator

import cv2
import numpy as np
import pytest
from rclpy.duration import Duration
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2D

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from ros_harness import moving_square_sequence
from siamtpn_core import Tracker
from tracker_harness import as_rgb_seen_by_node, encode, expected_centre_size

FRAMES, BOXES = moving_square_sequence(8)
TARGET_SET = r'target \d+ set: '  # what tracker_node logs when it takes a target


@launch_pytest.fixture(scope='module')
def tracker_launch(ros_env: dict, project_checkpoint: pathlib.Path) -> launch_helpers.LaunchFixture:
    return launch_helpers.isolated(ros_env, launch_helpers.tracker(project_checkpoint))


pytestmark = pytest.mark.launch(fixture=tracker_launch)


@pytest.mark.parametrize('encoding, pad', [('bgr8', 0), ('rgb8', 0), ('mono8', 0), ('rgba8', 0),
                                           ('bgra8', 0), ('bgr8', 7), ('yuv422', 4), ('yuyv', 0)])
def test_raw_encodings_give_core_boxes_bit_identical(ros_env, project_checkpoint, shared_node, encoding, pad):
    node = shared_node
    frames = [as_rgb_seen_by_node(f, encoding) for f in FRAMES]
    node.publish(encode(FRAMES[0], encoding, pad))
    ok, reason = node.set_target([int(v) for v in BOXES[0]])  # integers, as `ros2 param set` sends
    assert ok, reason
    core = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
    core.init(frames[0], BOXES[0])
    ids = set()
    for rgb, sent in zip(frames[1:], FRAMES[1:]):
        before = len(node.detections)
        timing = node.publish(encode(sent, encoding, pad))
        assert len(node.detections) == before + 1, timing
        expected = core.track(rgb)
        assert node.last_box() == expected_centre_size(expected.box_xywh)
        assert node.detections[-1].results[0].hypothesis.score == pytest.approx(expected.score, abs=1e-12)
        stamp = node.detections[-1].header.stamp
        assert (stamp.sec, stamp.nanosec) == node.stamp
        assert timing['state'] == 'TRACKING' and float(timing['total_ms']) > 0
        # the frame's age on arrival, then its age when its timing went out
        assert 0 <= float(timing['transport_ms']) <= float(timing['latency_ms'])
        ids.add(node.detections[-1].id)
    assert len(ids) == 1


@pytest.fixture(scope='module')
def shared_node(tracker_launch: launch_helpers.LaunchFixture,
                event_loop: asyncio.AbstractEventLoop) -> Iterator[launch_helpers.LaunchedTracker]:
    yield from launch_helpers.launched_tracker(tracker_launch, event_loop)


@pytest.mark.launch(fixture=tracker_launch, shutdown=True)
def test_node_exits_with_code_zero_on_sigint(tracker_launch):
    tracker_launch[1].assert_stopped_on_sigint()


def test_each_new_target_gets_a_new_id(shared_node):
    node = shared_node
    ids = []
    for _ in range(2):
        node.publish(encode(FRAMES[0], 'rgb8'))
        assert node.set_target([60.0, 70.0, 40.0, 40.0])[0]
        node.publish(encode(FRAMES[1], 'rgb8'))
        ids.append(node.detections[-1].id)
    assert ids[0] != ids[1] and all(ids)


@pytest.mark.parametrize('box, reason', [
    ([float('nan'), 1.0, 10.0, 10.0], 'not finite'),
    ([1.0, 1.0, -10.0, 10.0], 'positive'),
    ([1000, 1000, 10, 10], 'outside'),
    ([60.0, 70.0, 5e-324, 19.3], "width and height must be at least 10 px (the tracker's minimum)"),
    ([60.0, 70.0, 40.0, 9.5], 'at least 10 px'),
    ([1, 2, 3], '4 values'),
    ('left corner', 'array of 4 numbers'),
])
def test_bad_target_boxes_are_refused_with_a_reason(shared_node, box, reason):
    shared_node.publish(encode(FRAMES[0], 'rgb8'))
    ok, text = shared_node.set_target(box)
    assert not ok and reason in text


def test_bad_parameter_values_and_types_are_refused(shared_node):
    client = shared_node.client
    results = client.set_parameters('tracker_node', {'score_threshold': 1.5})
    assert not results[0].successful and 'score_threshold' in results[0].reason
    results = client.set_parameters('tracker_node', {'lost_after_frames': 'many'})
    assert not results[0].successful
    results = client.set_parameters('tracker_node', {'weights': '/other.pth'})
    assert not results[0].successful and 'restart' in results[0].reason
    results = client.set_parameters('tracker_node', {'robust_size_penalty': 'strong'})
    assert not results[0].successful
    results = client.set_parameters('tracker_node', {'robust_window_influence': 0.5})
    assert not results[0].successful and 'restart' in results[0].reason
    results = client.set_parameters('tracker_node', {'robust_own_slack': 'tight'})
    assert not results[0].successful
    results = client.set_parameters('tracker_node', {'robust_own_slack': 0.1})
    assert not results[0].successful and 'restart' in results[0].reason


def test_malformed_frames_are_survived_and_tracking_goes_on(shared_node, project_checkpoint):
    node = shared_node
    node.publish(encode(FRAMES[0], 'rgb8'))
    assert node.set_target(list(BOXES[0]))[0]
    good = encode(FRAMES[1], 'rgb8')
    short = encode(FRAMES[1], 'rgb8')
    short.data = bytes(short.data)[:1000]
    empty = Image(height=0, width=0, encoding='rgb8', step=0, data=b'')
    unknown = encode(FRAMES[1], 'rgb8')
    unknown.encoding = '32FC1'
    small = encode(cv2.resize(FRAMES[1], (160, 120)), 'rgb8')
    for bad in (short, empty, unknown):
        node.publish(bad, wait_timing=False)
        assert node.launched.running()
    count = len(node.detections)
    node.publish(good)
    assert len(node.detections) == count + 1
    core = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
    core.init(FRAMES[0], BOXES[0])
    assert node.last_box() == expected_centre_size(core.track(FRAMES[1]).box_xywh)
    # The camera halves its resolution (same aspect ratio): the track is rescaled and goes on.
    count = len(node.detections)
    assert node.publish(small)['state'] == 'TRACKING'
    assert len(node.detections) == count + 1
    core.rescale(0.5, 0.5)
    assert node.last_box() == expected_centre_size(core.track(cv2.resize(FRAMES[1], (160, 120))).box_xywh)


def test_init_topic_with_older_stamp_initialises_on_that_frame(shared_node, project_checkpoint):
    node = shared_node
    stamps = []
    noise = np.random.default_rng(9).integers(0, 256, FRAMES[0].shape, dtype=np.uint8)
    for frame in (FRAMES[0], FRAMES[1], FRAMES[2], noise):
        node.publish(encode(frame, 'rgb8'))
        stamps.append(node.stamp)
    init = Detection2D()
    init.header.stamp.sec, init.header.stamp.nanosec = stamps[1]
    x, y, w, h = BOXES[1]
    init.bbox.center.position.x, init.bbox.center.position.y = x + w / 2, y + h / 2
    init.bbox.size_x, init.bbox.size_y = w, h
    taken = len(re.findall(TARGET_SET, node.launched.output()))
    node.init_pub.publish(init)
    assert node.init_pub.wait_for_all_acked(Duration(seconds=10))
    # The node's reader has it; the frame goes once the node says it took the target (its callback
    # may run late on a loaded machine, and a frame before it would be tracked on the old target).
    assert node.client.spin_until(lambda: len(re.findall(TARGET_SET, node.launched.output())) > taken, 30), (
        f'no "target N set" in 30 s after ~/init was acknowledged:\n{node.launched.output()[-2000:]}')
    node.publish(encode(FRAMES[4], 'rgb8'))
    core = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
    core.init(FRAMES[1], BOXES[1])
    expected = core.track(FRAMES[4])
    assert node.last_box() == expected_centre_size(expected.box_xywh)
    assert node.detections[-1].results[0].hypothesis.score == expected.score
    latest = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
    latest.init(noise, BOXES[1])  # what initialising on the latest frame would have given
    assert latest.track(FRAMES[4]).score != expected.score


def test_a_degenerate_init_box_is_refused_and_the_node_goes_on(shared_node):
    """What a Python int in size_x becomes without field checks (5e-324) is refused, not tracked."""
    node = shared_node
    node.publish(encode(FRAMES[0], 'rgb8'))
    assert node.set_target([])[0]
    init = Detection2D()
    init.header.stamp.sec, init.header.stamp.nanosec = node.stamp
    init.bbox.center.position.x, init.bbox.center.position.y = 80.0, 90.0   # inside the 320x240 frame
    init.bbox.size_x, init.bbox.size_y = 5e-324, 19.3
    node.init_pub.publish(init)
    assert node.init_pub.wait_for_all_acked(Duration(seconds=10))
    refusal = '5e-324, 19.3]: width and height must be at least 10 px'
    refused = node.client.spin_until(lambda: refusal in node.launched.output(), 10)
    output = node.launched.output()
    assert refused and '~/init refused: target_box [80.0, ' in output, output[-2000:]
    count = len(node.detections)
    assert node.publish(encode(FRAMES[1], 'rgb8'))['state'] == 'IDLE'
    assert len(node.detections) == count and node.launched.running()
    assert node.set_target(list(BOXES[1]))[0]   # a real box is taken as before
    assert node.publish(encode(FRAMES[2], 'rgb8'))['state'] == 'TRACKING'


def test_stop_service_and_empty_target_stop_detections(shared_node):
    node = shared_node
    node.publish(encode(FRAMES[0], 'rgb8'))
    assert node.set_target(list(BOXES[0]))[0]
    node.publish(encode(FRAMES[1], 'rgb8'))
    client = node.client.node.create_client(Trigger, '/tracker_node/stop')
    assert node.client.spin_until(client.service_is_ready, 10)
    started = time.monotonic()
    future = client.call_async(Trigger.Request())
    assert node.client.spin_until(future.done, 10) and future.result().success
    assert time.monotonic() - started < 2.0
    count = len(node.detections)
    assert node.publish(encode(FRAMES[2], 'rgb8'))['state'] == 'IDLE'
    assert len(node.detections) == count
    assert node.set_target(list(BOXES[0]))[0]
    node.publish(encode(FRAMES[1], 'rgb8'))
    assert node.set_target([])[0]
    count = len(node.detections)
    assert node.publish(encode(FRAMES[2], 'rgb8'))['state'] == 'IDLE'
    assert len(node.detections) == count


def test_the_console_s_minimum_side_is_the_tracker_s() -> None:
    from siamtpn_core.tracker import TrackerConfig
    from siamtpn_ros.tracking.tracker_parameters import DEFAULT_MIN_SIDE
    assert DEFAULT_MIN_SIDE == TrackerConfig().min_side
