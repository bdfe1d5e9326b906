"""tracker_node processes of their own: real frames, compressed input, fast streams, bad weights."""
import cv2
import numpy as np
import pytest
from sensor_msgs.msg import CompressedImage

from conftest import SEQUENCES
from ros_harness import moving_square_sequence, start_node
from siamtpn_core import Tracker
from siamtpn_core.sequences import read_groundtruth, read_rgb
from tracker_harness import encode, expected_centre_size, TrackerUnderTest

FRAMES, BOXES = moving_square_sequence(8)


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
        final = {kv.key: kv.value for kv in node.timings[-1].status[0].values}
        assert processed < 45, f'{processed} frames processed: no frame was skipped'
        assert int(final['dropped_frames']) > 0
    finally:
        node.close()


def test_missing_weights_exit_non_zero_with_clear_error(ros_env):
    process = start_node('tracker_node', ros_env, {'weights': '/no/such/file.pth'})
    output, _ = process.communicate(timeout=60)
    assert process.returncode != 0
    assert 'checkpoint file not found' in output and "parameter 'weights'" in output


def test_corrupt_weights_exit_non_zero(ros_env, tmp_path):
    bad = tmp_path / 'corrupt.pth'
    bad.write_bytes(b'PK\x03\x04 garbage')
    process = start_node('tracker_node', ros_env, {'weights': str(bad)})
    output, _ = process.communicate(timeout=60)
    assert process.returncode != 0 and str(bad) in output


@pytest.mark.parametrize('backend, precision, message', [
    ('tensorrt', 'fp32', "backend='tensorrt' refused"),
    ('onnxruntime', 'bf16', "precision='bf16' refused: backend onnxruntime runs fp32")])
def test_unusable_backend_or_precision_exit_non_zero(ros_env, project_checkpoint, backend, precision,
                                                     message):
    parameters = {'weights': str(project_checkpoint), 'backend': backend, 'precision': precision}
    process = start_node('tracker_node', ros_env, parameters)
    output, _ = process.communicate(timeout=60)
    assert process.returncode != 0 and message in output


@pytest.mark.parametrize('backend, precision', [('openvino', 'fp32'), ('amx', 'bf16')])
def test_fast_backends_run_in_the_node_and_timing_says_which(ros_env, project_checkpoint, backend, precision):
    pytest.importorskip('openvino')
    from siamtpn_core.kernels.amx_neck import amx_available
    # without AMX, 'amx' runs OpenVINO, in bf16 where the CPU has it: timing must say what really ran
    expected = (backend, precision) if backend != 'amx' or amx_available() else ('openvino', None)
    node = TrackerUnderTest(ros_env, project_checkpoint, backend=backend, precision=precision)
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
