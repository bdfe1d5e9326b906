"""tracker_node as a running process over DDS: boxes equal siamtpn_core's, bad input survived."""
import time

import cv2
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2D

from conftest import SEQUENCES
from ros_harness import Client, moving_square_sequence, start_node, stop_node
from siamtpn_core import Tracker
from siamtpn_core.sequences import read_groundtruth, read_rgb

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
FRAMES, BOXES = moving_square_sequence(8)


def encode(rgb: np.ndarray, encoding: str, pad: int = 0) -> Image:
    """An Image message of the RGB frame in `encoding`, rows padded by `pad` bytes."""
    conversions = {'rgb8': None, 'bgr8': cv2.COLOR_RGB2BGR, 'rgba8': cv2.COLOR_RGB2RGBA,
                   'bgra8': cv2.COLOR_RGB2BGRA, 'mono8': cv2.COLOR_RGB2GRAY}
    code = conversions[encoding]
    pixels = rgb if code is None else cv2.cvtColor(rgb, code)
    height, width = pixels.shape[:2]
    rows = pixels.reshape(height, -1)
    padded = np.zeros((height, rows.shape[1] + pad), np.uint8)
    padded[:, :rows.shape[1]] = rows
    return Image(height=height, width=width, encoding=encoding, step=padded.shape[1], data=padded.tobytes())


def as_rgb_seen_by_node(rgb: np.ndarray, encoding: str) -> np.ndarray:
    if encoding == 'mono8':
        return cv2.cvtColor(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)
    return rgb


class TrackerUnderTest:
    """A running tracker_node and a client that feeds it frames one at a time (lockstep)."""

    def __init__(self, env: dict, weights, **parameters) -> None:
        params = {'weights': str(weights), 'image_reliability': 'reliable', 'score_threshold': 0.0,
                  'max_frame_age_ms': 0.0, **parameters}
        self.process = start_node('tracker_node', env, params, remaps=['image:=/test/image'])
        self.client = Client('tracker_test_client')
        node = self.client.node
        self.detections, self.timings = [], []
        node.create_subscription(Detection2D, '/tracker_node/detection', self.detections.append, RELIABLE)
        node.create_subscription(DiagnosticArray, '/tracker_node/timing', self.timings.append, RELIABLE)
        self.image_pub = node.create_publisher(Image, '/test/image', RELIABLE)
        self.compressed_pub = node.create_publisher(CompressedImage, '/test/image/compressed', RELIABLE)
        self.init_pub = node.create_publisher(Detection2D, '/tracker_node/init', RELIABLE)
        self.stamp = 0
        ready = self.client.spin_until(lambda: self.image_pub.get_subscription_count() > 0
                                       or self.compressed_pub.get_subscription_count() > 0, 60)
        assert ready, f'tracker_node did not subscribe:\n{self.close()}'
        self._warm_up()

    def _warm_up(self) -> None:
        """Publish blank frames until one is answered, so discovery is complete both ways."""
        blank = np.zeros((8, 8, 3), np.uint8)
        msg = encode(blank, 'rgb8')
        if self.compressed_pub.get_subscription_count() > 0:
            msg = CompressedImage(format='png', data=cv2.imencode('.png', blank)[1].tobytes())
        publisher = self.compressed_pub if isinstance(msg, CompressedImage) else self.image_pub
        for _ in range(60):
            publisher.publish(msg)
            if self.client.spin_until(lambda: len(self.timings) > 0, 0.5):
                break
        assert self.timings, f'tracker_node never answered a frame:\n{self.close()}'
        self.client.spin_for(0.3)
        self.timings.clear()

    def publish(self, msg, wait_timing: bool = True) -> dict:
        """Publish one frame with a fresh stamp; wait for its timing message when tracking."""
        self.stamp += 1
        msg.header.stamp.sec, msg.header.frame_id = self.stamp, 'camera'
        count = len(self.timings)
        (self.compressed_pub if isinstance(msg, CompressedImage) else self.image_pub).publish(msg)
        if wait_timing:
            assert self.client.spin_until(lambda: len(self.timings) > count, 30), 'no timing for frame'
            status = self.timings[-1].status[0]
            return {kv.key: kv.value for kv in status.values}
        self.client.spin_for(0.2)
        return {}

    def set_target(self, box) -> tuple:
        result = self.client.set_parameters('tracker_node', {'target_box': box})[0]
        return result.successful, result.reason

    def last_box(self) -> tuple:
        det = self.detections[-1]
        return (det.bbox.center.position.x, det.bbox.center.position.y, det.bbox.size_x, det.bbox.size_y)

    def close(self) -> str:
        self.client.close()
        return stop_node(self.process)


def expected_centre_size(box) -> tuple:
    x, y, w, h = box
    return (x + w / 2.0, y + h / 2.0, w, h)


@pytest.fixture
def node_env(ros_env):
    return ros_env


@pytest.mark.parametrize('encoding, pad', [('bgr8', 0), ('rgb8', 0), ('mono8', 0), ('rgba8', 0),
                                           ('bgra8', 0), ('bgr8', 7)])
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
        assert node.detections[-1].header.stamp.sec == node.stamp
        assert timing['state'] == 'TRACKING' and float(timing['total_ms']) > 0
        ids.add(node.detections[-1].id)
    assert len(ids) == 1


@pytest.fixture(scope='module')
def shared_node(ros_env, project_checkpoint):
    node = TrackerUnderTest(ros_env, project_checkpoint)
    yield node
    output = node.close()
    assert node.process.returncode == 0, output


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
        assert node.process.poll() is None
    count = len(node.detections)
    node.publish(good)
    assert len(node.detections) == count + 1
    core = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
    core.init(FRAMES[0], BOXES[0])
    assert node.last_box() == expected_centre_size(core.track(FRAMES[1]).box_xywh)
    node.publish(small, wait_timing=False)  # resolution change: tracking stops, node stays up
    assert node.process.poll() is None
    assert node.publish(encode(cv2.resize(FRAMES[2], (160, 120)), 'rgb8'))['state'] == 'IDLE'
    assert node.set_target([10, 10, 30, 30])[0]
    node.publish(encode(cv2.resize(FRAMES[2], (160, 120)), 'rgb8'))


def test_init_topic_with_older_stamp_initialises_on_that_frame(shared_node, project_checkpoint):
    node = shared_node
    stamps = []
    noise = np.random.default_rng(9).integers(0, 256, FRAMES[0].shape, dtype=np.uint8)
    for frame in (FRAMES[0], FRAMES[1], FRAMES[2], noise):
        node.publish(encode(frame, 'rgb8'))
        stamps.append(node.stamp)
    init = Detection2D()
    init.header.stamp.sec = stamps[1]
    x, y, w, h = BOXES[1]
    init.bbox.center.position.x, init.bbox.center.position.y = x + w / 2, y + h / 2
    init.bbox.size_x, init.bbox.size_y = w, h
    node.init_pub.publish(init)
    node.client.spin_for(1.0)
    node.publish(encode(FRAMES[4], 'rgb8'))
    core = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
    core.init(FRAMES[1], BOXES[1])
    expected = core.track(FRAMES[4])
    assert node.last_box() == expected_centre_size(expected.box_xywh)
    assert node.detections[-1].results[0].hypothesis.score == expected.score
    latest = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
    latest.init(noise, BOXES[1])  # what initialising on the latest frame would have given
    assert latest.track(FRAMES[4]).score != expected.score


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


def test_real_sequence_boxes_equal_core(ros_env, reference_checkpoint):
    seq = SEQUENCES / 'otb_crossing'
    if not seq.exists():
        pytest.skip(f'{seq} absent (../shared)')
    frames = [read_rgb(p) for p in sorted((seq / 'img').glob('*.jpg'))[:6]]
    box = read_groundtruth(seq / 'groundtruth.txt')[0]
    node = TrackerUnderTest(ros_env, reference_checkpoint)
    try:
        node.publish(encode(frames[0], 'bgr8'))
        assert node.set_target(list(box))[0]
        core = Tracker.from_checkpoint(str(reference_checkpoint), score_threshold=0.0)
        core.init(frames[0], box)
        for frame in frames[1:]:
            node.publish(encode(frame, 'bgr8'))
            assert node.last_box() == expected_centre_size(core.track(frame).box_xywh)
    finally:
        node.close()


@pytest.mark.parametrize('fmt', ['png', 'jpeg'])
def test_compressed_images_give_core_boxes(ros_env, project_checkpoint, fmt):
    node = TrackerUnderTest(ros_env, project_checkpoint, compressed=True)
    try:
        def compress(rgb):
            bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
            ok, data = cv2.imencode('.png' if fmt == 'png' else '.jpg', bgr)
            return CompressedImage(format=fmt, data=data.tobytes())
        decoded = [cv2.cvtColor(cv2.imdecode(np.frombuffer(bytes(compress(f).data), np.uint8),
                                             cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB) for f in FRAMES[:4]]
        if fmt == 'png':
            assert all(np.array_equal(a, b) for a, b in zip(decoded, FRAMES))
        node.publish(compress(FRAMES[0]))
        assert node.set_target(list(BOXES[0]))[0]
        core = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
        core.init(decoded[0], BOXES[0])
        for frame, seen in zip(FRAMES[1:4], decoded[1:]):
            node.publish(compress(frame))
            assert node.last_box() == expected_centre_size(core.track(seen).box_xywh)
        bad = CompressedImage(format='jpeg', data=b'not a jpeg')
        node.publish(bad, wait_timing=False)
        assert node.process.poll() is None
    finally:
        node.close()


def test_fast_stream_keeps_up_with_newest_frame(ros_env, project_checkpoint):
    node = TrackerUnderTest(ros_env, project_checkpoint, image_reliability='best_effort',
                            max_frame_age_ms=0.0)
    try:
        frames, boxes = moving_square_sequence(60)
        node.publish(encode(frames[0], 'rgb8'))
        assert node.set_target(list(boxes[0]))[0]
        for frame in frames[1:]:  # ~200 Hz, far faster than the tracker
            node.stamp += 1
            msg = encode(frame, 'rgb8')
            msg.header.stamp.sec = node.stamp
            node.image_pub.publish(msg)
            node.client.spin_for(0.005)
        last = node.stamp
        newest = node.client.spin_until(
            lambda: node.timings and node.timings[-1].header.stamp.sec == last, 10)
        assert newest, 'the newest frame was never processed'
        node.client.spin_for(0.5)
        processed = len(node.timings)
        final = {kv.key: kv.value for kv in node.timings[-1].status[0].values}
        assert processed < 45, f'{processed} frames processed: no frame was skipped'
        assert int(final['dropped_frames']) > 0
    finally:
        node.close()


@pytest.mark.parametrize('weights, message', [('', "parameter 'weights' is empty"),
                                              ('/no/such/file.pth', 'checkpoint file not found')])
def test_missing_weights_exit_non_zero_with_clear_error(ros_env, weights, message):
    process = start_node('tracker_node', ros_env, {'weights': f'"{weights}"' if not weights else weights})
    output, _ = process.communicate(timeout=60)
    assert process.returncode != 0
    assert message in output and 'weights' in output


def test_corrupt_weights_exit_non_zero(ros_env, tmp_path):
    bad = tmp_path / 'corrupt.pth'
    bad.write_bytes(b'PK\x03\x04 garbage')
    process = start_node('tracker_node', ros_env, {'weights': str(bad)})
    output, _ = process.communicate(timeout=60)
    assert process.returncode != 0 and str(bad) in output
