"""tracker_node launched per test (launch_pytest): real frames, default model, compressed, fast, bad weights.

Each test is a generator: the part before `yield` runs while launch drives the node, the part after
once launch has shut it down (its exit code and whole output known).
"""
import pathlib

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import CompressedImage

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from conftest import require, SEQUENCES
from launch_helpers import LaunchedNode, LaunchedTracker
from ros_harness import moving_square_sequence
from siamtpn_core import Tracker
from siamtpn_core.checkpoint import SHIPPED_MODELS
from siamtpn_core.evaluation.metrics import iou
from siamtpn_core.sequences import groundtruth_array, list_frames, read_groundtruth, read_rgb
from siamtpn_ros.common.messages import timing_values
from tracker_harness import encode, expected_centre_size

FRAMES, BOXES = moving_square_sequence(8)
REAL_SEQUENCE = SEQUENCES / 'otb_crossing'


@launch_pytest.fixture
def reference_tracker(ros_env: dict, reference_checkpoint: pathlib.Path) -> launch_helpers.LaunchFixture:
    require(REAL_SEQUENCE, 'real evaluation sequence')
    return launch_helpers.isolated(ros_env, launch_helpers.tracker(reference_checkpoint))


@pytest.mark.launch(fixture=reference_tracker)
def test_real_sequence_boxes_equal_core(reference_tracker, reference_checkpoint):
    seq = REAL_SEQUENCE
    frames = [read_rgb(p) for p in sorted((seq / 'img').glob('*.jpg'))[:6]]
    box = read_groundtruth(seq / 'groundtruth.txt')[0]
    node = LaunchedTracker(reference_tracker[1])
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
    yield
    reference_tracker[1].assert_stopped_on_sigint()


@launch_pytest.fixture
def default_model_tracker(ros_env: dict, model: str) -> launch_helpers.LaunchFixture:
    require(REAL_SEQUENCE, 'real evaluation sequence')
    node = launch_helpers.tracker(None, backend='auto', precision='auto', score_threshold=0.3,  # defaults
                                  model=model)
    return launch_helpers.isolated(ros_env, node)


@pytest.mark.launch(fixture=default_model_tracker)
@pytest.mark.parametrize('model', sorted(SHIPPED_MODELS))
def test_tracker_node_without_weights_tracks_a_real_sequence(default_model_tracker, model) -> None:
    sequence = REAL_SEQUENCE
    frames = [read_rgb(p) for p in list_frames(sequence)[:21]]
    truth = groundtruth_array(sequence / 'groundtruth.txt')[:21]
    node = LaunchedTracker(default_model_tracker[1])
    timings = node.timings
    try:
        node.publish(encode(frames[0], 'bgr8'))  # its IDLE timing: the node has a frame to pick on
        ok, reason = node.set_target([float(v) for v in truth[0]])
        assert ok, reason
        boxes = []
        for frame in frames[1:]:
            count = len(node.detections)
            node.publish(encode(frame, 'bgr8'))
            assert node.client.spin_until(lambda: len(node.detections) > count, 10), 'frame without detection'
            boxes.append(node.last_box())
    finally:
        node.close()
    yield
    output = default_model_tracker[1].assert_stopped_on_sigint()
    # the node names the installed copy of the model `model` names
    assert f'loading the {model} model' in output and SHIPPED_MODELS[model].name in output
    chosen = timing_values(timings[-1])
    assert f"running {chosen['backend']} {chosen['precision']}" in output
    corners = np.array([(cx - w / 2, cy - h / 2, w, h) for cx, cy, w, h in boxes])
    overlaps = iou(corners, truth[1:])
    assert (overlaps >= 0.5).mean() >= 0.75, f'IoU per frame: {np.round(overlaps, 2)}'


@launch_pytest.fixture
def compressed_tracker(ros_env: dict, project_checkpoint: pathlib.Path) -> launch_helpers.LaunchFixture:
    return launch_helpers.isolated(ros_env, launch_helpers.tracker(project_checkpoint, compressed=True))


@pytest.mark.launch(fixture=compressed_tracker)
@pytest.mark.parametrize('fmt', ['png', 'jpeg'])
def test_compressed_images_give_core_boxes(compressed_tracker, project_checkpoint, fmt):
    node = LaunchedTracker(compressed_tracker[1])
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
        assert node.launched.running()
    finally:
        node.close()
    yield
    compressed_tracker[1].assert_stopped_on_sigint()


@launch_pytest.fixture
def best_effort_tracker(ros_env: dict, project_checkpoint: pathlib.Path) -> launch_helpers.LaunchFixture:
    node = launch_helpers.tracker(project_checkpoint, image_reliability='best_effort', max_frame_age_ms=0.0)
    return launch_helpers.isolated(ros_env, node)


@pytest.mark.launch(fixture=best_effort_tracker)
def test_fast_stream_keeps_up_with_newest_frame(best_effort_tracker):
    node = LaunchedTracker(best_effort_tracker[1])
    try:
        frames, boxes = moving_square_sequence(60)
        node.publish(encode(frames[0], 'rgb8'))
        assert node.set_target(list(boxes[0]))[0]
        sent = 0
        for frame in frames[1:]:  # ~200 Hz, far faster than the tracker
            sent += 1
            msg = encode(frame, 'rgb8')
            msg.header.stamp.sec = sent
            node.image_pub.publish(msg)
            node.client.spin_for(0.005)
        last = sent
        newest = node.client.spin_until(
            lambda: node.timings and node.timings[-1].header.stamp.sec == last, 10)
        assert newest, 'the newest frame was never processed'
        node.client.spin_for(0.5)
        processed = len(node.timings)
        final = timing_values(node.timings[-1])
        assert processed < 45, f'{processed} frames processed: no frame was skipped'
        assert int(final['dropped_frames']) > 0
    finally:
        node.close()
    yield
    best_effort_tracker[1].assert_stopped_on_sigint()


@launch_pytest.fixture
def refused_start(ros_env: dict, parameters: dict) -> launch_helpers.LaunchFixture:
    return launch_helpers.isolated(ros_env, LaunchedNode('tracker_node', parameters))


@pytest.mark.launch(fixture=refused_start)
@pytest.mark.parametrize('parameters, messages', [
    ({'weights': '/no/such/file.pth'}, ('checkpoint file not found', "parameter 'weights'")),
    ({'model': 'accurate'}, ("model='accurate' refused: must be one of default, fast",))])
def test_missing_weights_or_an_unknown_model_exit_non_zero_with_clear_error(
        refused_start, parameters, messages):
    assert refused_start[1].wait_for_exit(60) is not None, 'tracker_node still running after 60 s'
    yield
    assert refused_start[1].return_code != 0
    assert all(message in refused_start[1].output() for message in messages), refused_start[1].output()


@launch_pytest.fixture
def corrupt_weights(ros_env: dict, tmp_path: pathlib.Path) -> launch_helpers.LaunchFixture:
    bad = tmp_path / 'corrupt.pth'
    bad.write_bytes(b'PK\x03\x04 garbage')
    return (*launch_helpers.isolated(ros_env, LaunchedNode('tracker_node', {'weights': str(bad)})), bad)


@pytest.mark.launch(fixture=corrupt_weights)
def test_corrupt_weights_exit_non_zero(corrupt_weights):
    _, node, bad = corrupt_weights
    assert node.wait_for_exit(60) is not None, 'tracker_node still running after 60 s'
    yield
    assert node.return_code != 0 and str(bad) in node.output()


@launch_pytest.fixture
def unusable_backend(ros_env: dict, project_checkpoint: pathlib.Path, backend: str,
                     precision: str) -> launch_helpers.LaunchFixture:
    parameters = {'weights': str(project_checkpoint), 'backend': backend, 'precision': precision}
    return launch_helpers.isolated(ros_env, LaunchedNode('tracker_node', parameters))


@pytest.mark.launch(fixture=unusable_backend)
@pytest.mark.parametrize('backend, precision, message', [
    ('tensorrt', 'fp32', "backend='tensorrt' refused"),
    ('onnxruntime', 'bf16', "precision='bf16' refused: backend onnxruntime runs fp32")])
def test_unusable_backend_or_precision_exit_non_zero(unusable_backend, backend, precision, message):
    assert unusable_backend[1].wait_for_exit(60) is not None, 'tracker_node still running after 60 s'
    yield
    assert unusable_backend[1].return_code != 0 and message in unusable_backend[1].output()


@launch_pytest.fixture
def fast_backend_tracker(ros_env: dict, project_checkpoint: pathlib.Path, backend: str,
                         precision: str) -> launch_helpers.LaunchFixture:
    pytest.importorskip('openvino')
    if precision == 'int8':
        pytest.importorskip('nncf', reason='int8 with openvino needs the nncf package')
    node = launch_helpers.tracker(project_checkpoint, backend=backend, precision=precision)
    return launch_helpers.isolated(ros_env, node)


@pytest.mark.launch(fixture=fast_backend_tracker)
@pytest.mark.parametrize('backend, precision', [('openvino', 'fp32'), ('amx', 'bf16'), ('openvino', 'int8')])
def test_fast_backends_run_in_the_node_and_timing_says_which(fast_backend_tracker, backend, precision):
    from siamtpn_core.kernels.amx_neck import amx_available
    # without AMX, 'amx' runs OpenVINO, in bf16 where the CPU has it: timing must say what really ran
    expected = (backend, precision) if backend != 'amx' or amx_available() else ('openvino', None)
    node = LaunchedTracker(fast_backend_tracker[1])
    try:
        frames, boxes = moving_square_sequence(3)
        node.publish(encode(frames[0], 'rgb8'))
        ok, reason = node.set_target(list(boxes[0]))
        assert ok, reason
        timing = node.publish(encode(frames[1], 'rgb8'))
        assert timing['backend'] == expected[0]
        assert timing['precision'] == expected[1] or expected[1] is None
        assert timing['state'] == 'TRACKING'
    finally:
        node.close()
    yield
    fast_backend_tracker[1].assert_stopped_on_sigint()
