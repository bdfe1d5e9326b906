"""tracker_node against what the field sends: stray frame sizes, foreign clocks, hostile payloads, fuzz.

Each node is started by a launch_pytest fixture; each test is a generator: the part before `yield`
runs while launch drives the node, the part after once launch has shut it down (exit code, output).
"""
import pathlib
import time

import cv2
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CompressedImage, Image

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from launch_helpers import LaunchedTracker
from ros_harness import moving_square_sequence
from siamtpn_core import Tracker
from siamtpn_ros.common.messages import timing_values
from tracker_harness import encode, expected_centre_size, png_declaring, TrackerClient

FRAMES, BOXES = moving_square_sequence(6)
FUZZ_MESSAGES = 10_000


def _rss_mib(pid: int) -> float:
    with open(f'/proc/{pid}/status') as handle:
        line = next(line for line in handle if line.startswith('VmRSS:'))
    return int(line.split()[1]) / 1024


def _core_box(weights, init_frame, init_box, frame) -> tuple:
    core = Tracker.from_checkpoint(str(weights), score_threshold=0.0)
    core.init(init_frame, init_box)
    return expected_centre_size(core.track(frame).box_xywh)


def _publish_at(node: TrackerClient, msg, stamp_ns: int, timeout: float = 30.0) -> dict:
    """Publish with a given stamp (not the harness's counter) and return the frame's timing, if any.

    A frame the node is expected to drop has no timing: give it a short `timeout`.
    """
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    count = len(node.timings)
    node.image_pub.publish(msg)
    if node.client.spin_until(lambda: len(node.timings) > count, timeout):
        return timing_values(node.timings[-1])
    return {}


def _frame_counts(timing: dict) -> tuple:
    """(refused, never tracked for another reason: dropped in the node or lost in transport)."""
    return int(timing['refused_frames']), int(timing['dropped_frames']) + int(timing['lost_frames'])


def _idle_after_repeats(node: TrackerClient, msg, most: int = 10) -> int:
    """Publish `msg` until a timing says IDLE; return how many were published (0: never IDLE)."""
    for published in range(1, most + 1):
        count = len(node.timings)
        node.publish(msg, wait_timing=False)
        if any(timing_values(t)['state'] == 'IDLE' for t in node.timings[count:]):
            return published
    return 0


@launch_pytest.fixture
def resolution_change_tracker(ros_env: dict,
                              project_checkpoint: pathlib.Path) -> launch_helpers.LaunchFixture:
    node = launch_helpers.tracker(project_checkpoint, resolution_change_frames=3)
    return launch_helpers.isolated(ros_env, node)


@pytest.mark.launch(fixture=resolution_change_tracker)
def test_stray_frames_are_refused_and_only_a_persistent_new_shape_ends_the_track(resolution_change_tracker,
                                                                                 project_checkpoint):
    node = LaunchedTracker(resolution_change_tracker[1])
    try:
        before = _frame_counts(node.publish(encode(FRAMES[0], 'bgr8')))
        assert node.set_target(list(BOXES[0]))[0]
        thumbnail = np.full((3, 3, 3), 200, np.uint8)
        other_shape = cv2.resize(FRAMES[1], (300, 100))
        for stray in (thumbnail, other_shape, other_shape):
            node.publish(encode(stray, 'bgr8'), wait_timing=False)
        timing = node.publish(encode(FRAMES[1], 'bgr8'))
        assert timing['state'] == 'TRACKING'
        refused, unseen = (after - first for after, first in zip(_frame_counts(timing), before))
        # Each stray was refused, or (on a loaded machine) replaced by the next before it was taken.
        assert refused >= 1 and refused + unseen == 3, timing
        assert node.last_box() == _core_box(project_checkpoint, FRAMES[0], BOXES[0], FRAMES[1])
        assert _idle_after_repeats(node, encode(other_shape, 'bgr8')) >= 3  # a shape that persists
    finally:
        node.close()
    yield
    output = resolution_change_tracker[1].assert_stopped_on_sigint()
    assert 'too small to track' in output and 'a stray frame?' in output
    assert 'for 3 frames in a row: tracking stopped' in output


@launch_pytest.fixture
def age_limited_tracker(ros_env: dict, project_checkpoint: pathlib.Path) -> launch_helpers.LaunchFixture:
    node = launch_helpers.tracker(project_checkpoint, max_frame_age_ms=2000.0)
    return launch_helpers.isolated(ros_env, node)


@pytest.mark.launch(fixture=age_limited_tracker)
def test_stamps_of_another_clock_are_tracked_and_stale_ones_on_ours_dropped(age_limited_tracker):
    node = LaunchedTracker(age_limited_tracker[1])
    try:
        node.publish(encode(FRAMES[0], 'rgb8'))
        assert node.set_target(list(BOXES[0]))[0]
        count = len(node.detections)
        for second, frame in enumerate(FRAMES[1:3], start=1):  # stamped 1, 2 s: 1970, another clock
            assert _publish_at(node, encode(frame, 'rgb8'), second * 1_000_000_000)['state'] == 'TRACKING'
        assert len(node.detections) == count + 2
        assert _publish_at(node, encode(FRAMES[3], 'rgb8'), time.time_ns() - 10_000_000_000, 3) == {}
        fresh = _publish_at(node, encode(FRAMES[4], 'rgb8'), time.time_ns())
        assert fresh['state'] == 'TRACKING' and int(fresh['dropped_frames']) == 1
        assert 0.0 <= float(fresh['latency_ms']) < 2000.0
    finally:
        node.close()
    yield
    output = age_limited_tracker[1].assert_stopped_on_sigint()
    assert output.count('come from another clock') == 1 and 'use_sim_time' in output


@launch_pytest.fixture
def sim_time_tracker(ros_env: dict, project_checkpoint: pathlib.Path) -> launch_helpers.LaunchFixture:
    node = launch_helpers.tracker(project_checkpoint, max_frame_age_ms=500.0, use_sim_time=True)
    return launch_helpers.isolated(ros_env, node)


@pytest.mark.launch(fixture=sim_time_tracker)
def test_use_sim_time_judges_frame_ages_on_the_clock_topic(sim_time_tracker):
    from rosgraph_msgs.msg import Clock
    node = LaunchedTracker(sim_time_tracker[1])
    clock_pub = node.client.node.create_publisher(Clock, '/clock', 10)
    sim_ns = 5_000 * 1_000_000_000

    def tick() -> None:
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = divmod(sim_ns, 1_000_000_000)
        clock_pub.publish(clock)
        node.client.spin_for(0.05)

    try:
        for _ in range(20):
            tick()
        node.publish(encode(FRAMES[0], 'rgb8'))
        assert node.set_target(list(BOXES[0]))[0]
        tick()
        recent = _publish_at(node, encode(FRAMES[1], 'rgb8'), sim_ns - 100_000_000)
        assert recent['state'] == 'TRACKING'
        assert 100.0 <= float(recent['latency_ms']) < 500.0  # on the simulated clock, not the wall clock
        assert _publish_at(node, encode(FRAMES[2], 'rgb8'), sim_ns - 2_000_000_000, 3) == {}
    finally:
        node.close()
    yield
    output = sim_time_tracker[1].assert_stopped_on_sigint()
    assert 'dropping a frame' in output


def _png(rgb: np.ndarray) -> bytes:
    return cv2.imencode('.png', cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()


def _jpeg(rgb: np.ndarray) -> bytes:
    return cv2.imencode('.jpg', cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))[1].tobytes()


@launch_pytest.fixture
def compressed_tracker(ros_env: dict, project_checkpoint: pathlib.Path) -> launch_helpers.LaunchFixture:
    return launch_helpers.isolated(ros_env, launch_helpers.tracker(project_checkpoint, compressed=True))


@pytest.mark.launch(fixture=compressed_tracker)
def test_hostile_compressed_payloads_are_refused_without_decoding(compressed_tracker, project_checkpoint):
    node = LaunchedTracker(compressed_tracker[1])
    try:
        before = _rss_mib(node.launched.pid())
        counts = _frame_counts(node.publish(CompressedImage(format='jpeg', data=_jpeg(FRAMES[0]))))
        good = _jpeg(FRAMES[0])
        noise = bytes(np.random.default_rng(1).integers(0, 256, 4000, dtype=np.uint8))
        hostile = [png_declaring(20000, 20000), b'', good[:len(good) // 2], noise, _png(FRAMES[0])[:-12]]
        for data in hostile * 3:
            node.publish(CompressedImage(format='jpeg', data=data), wait_timing=False)
        assert node.launched.running()
        assert _rss_mib(node.launched.pid()) - before < 100  # the bomb alone would take 1.2 GB
        decoded = [cv2.cvtColor(cv2.imdecode(np.frombuffer(_jpeg(f), np.uint8), cv2.IMREAD_COLOR),
                                cv2.COLOR_BGR2RGB) for f in FRAMES[:2]]
        node.publish(CompressedImage(format='jpeg', data=_jpeg(FRAMES[0])))
        assert node.set_target(list(BOXES[0]))[0]
        timing = node.publish(CompressedImage(format='jpeg', data=_jpeg(FRAMES[1])))
        refused, unseen = (after - first for after, first in zip(_frame_counts(timing), counts))
        # Every payload was refused, or replaced by the next one before the node took it (load).
        assert refused >= len(hostile) and refused + unseen == len(hostile) * 3, timing
        assert node.last_box() == _core_box(project_checkpoint, decoded[0], BOXES[0], decoded[1])
    finally:
        node.close()
    yield
    output = compressed_tracker[1].assert_stopped_on_sigint()
    assert 'above max_image_pixels' in output


def _fuzzed(rng: np.random.Generator, valid: list) -> bytes:
    """One generated message: random fields, flipped bits or a cut in a valid one, absurd sizes."""
    kind = rng.integers(4)
    if kind == 0:  # random field values
        return serialize_message(Image(
            height=int(rng.integers(0, 2 ** 32)) if rng.random() < 0.3 else int(rng.integers(0, 200)),
            width=int(rng.integers(0, 2 ** 32)) if rng.random() < 0.3 else int(rng.integers(0, 200)),
            encoding=str(rng.choice(['rgb8', 'bgr8', 'mono8', 'yuv422', '32FC1', 'bayer_rggb8', '', 'x9'])),
            step=int(rng.integers(0, 2 ** 32)) if rng.random() < 0.3 else int(rng.integers(0, 800)),
            data=bytes(rng.integers(0, 256, int(rng.integers(0, 5000)), dtype=np.uint8))))
    base = bytearray(valid[int(rng.integers(len(valid)))])
    if kind == 1:  # flipped bits, mostly in the header and sizes
        for _ in range(int(rng.integers(1, 9))):
            span = min(len(base), 96) if rng.random() < 0.7 else len(base)
            where = int(rng.integers(span))
            base[where] ^= 1 << int(rng.integers(8))
        return bytes(base)
    if kind == 2:  # cut short
        return bytes(base[:int(rng.integers(0, len(base)))])
    return bytes(rng.integers(0, 256, int(rng.integers(0, 3000)), dtype=np.uint8))  # not CDR at all


def _compressed_valid() -> list:
    small = cv2.resize(FRAMES[0], (160, 120))
    return [serialize_message(CompressedImage(format=f, data=d))
            for f, d in (('jpeg', _jpeg(small)), ('png', _png(small)), ('png', png_declaring(20000, 20000)))]


@launch_pytest.fixture
def fuzzed_tracker(ros_env: dict, project_checkpoint: pathlib.Path,
                   compressed: bool) -> launch_helpers.LaunchFixture:
    return launch_helpers.isolated(ros_env, launch_helpers.tracker(project_checkpoint, compressed=compressed))


@pytest.mark.launch(fixture=fuzzed_tracker)
@pytest.mark.parametrize('compressed', [False, True], ids=['image', 'compressed'])
def test_fuzzed_messages_leave_the_node_up_and_tracking_exact(fuzzed_tracker, project_checkpoint, compressed):
    node = LaunchedTracker(fuzzed_tracker[1])
    publisher = node.compressed_pub if compressed else node.image_pub
    valid = _compressed_valid() if compressed else \
        [serialize_message(encode(cv2.resize(FRAMES[0], (160, 120)), e)) for e in ('bgr8', 'mono8', 'yuv422')]
    rng = np.random.default_rng(17)
    try:
        node.publish(encode(FRAMES[0], 'bgr8') if not compressed else
                     CompressedImage(format='jpeg', data=_jpeg(FRAMES[0])))
        assert node.set_target(list(BOXES[0]))[0]  # a track under way while the fuzz arrives
        rss = []
        for index in range(FUZZ_MESSAGES):
            publisher.publish(_fuzzed(rng, valid))
            time.sleep(0.001)  # paced, so that the depth-1 queue hands most messages to the node
            if index % 50 == 49:
                node.client.spin_for(0.002)
            if index in (FUZZ_MESSAGES // 5, FUZZ_MESSAGES - 1):
                node.client.spin_for(1.0)
                assert node.launched.running(), 'the node died'
                rss.append(_rss_mib(node.launched.pid()))
        assert rss[1] - rss[0] < 30, f'RSS grew {rss[0]:.0f} -> {rss[1]:.0f} MiB during the fuzz'
        frames = FRAMES[2:4]
        if compressed:
            frames = [cv2.cvtColor(cv2.imdecode(np.frombuffer(_jpeg(f), np.uint8), cv2.IMREAD_COLOR),
                                   cv2.COLOR_BGR2RGB) for f in frames]
        message = (lambda f: CompressedImage(format='jpeg', data=_jpeg(f))) if compressed else \
            (lambda f: encode(f, 'rgb8'))
        node.publish(message(FRAMES[2]))
        assert node.set_target(list(BOXES[2]))[0]
        timing = node.publish(message(FRAMES[3]))
        assert timing['state'] == 'TRACKING'
        assert node.last_box() == _core_box(project_checkpoint, frames[0], BOXES[2], frames[1])
        # Hundreds of generated messages reached the node and were refused; how many the depth-1 queue
        # replaces before they are taken depends on the machine's load (824 of 10,000 were refused
        # once under CI load), so the floor only proves that they arrived. The three good frames were
        # taken, not refused.
        assert int(timing['refused_frames']) > FUZZ_MESSAGES // 50, timing
        assert int(timing['received_frames']) >= int(timing['refused_frames']) + 3, timing
    finally:
        node.close()
    yield
    fuzzed_tracker[1].assert_stopped_on_sigint()
