"""Bag tools: OPE metrics by hand, seq2bag -> bag_replay -> evaluate through a running tracker_node."""
import json
import math
import subprocess

import cv2
import pytest

from conftest import EXECUTABLES
from ros_harness import start_node, stop_node
from siamtpn_core import Tracker
from siamtpn_core.evaluation.metrics import evaluate
from siamtpn_core.synthetic import ProceduralSequence
from siamtpn_ros.bags.bag_io import detection_box, read_messages, stamp_ns, topics

BOX = [[10.0, 20.0, 10.0, 10.0]] * 4


def test_identical_boxes_score_the_toolkit_maximum() -> None:
    result = evaluate(BOX, BOX)
    # OTB counts IoU strictly above each of 21 thresholds: a perfect tracker fails only at 1.0.
    assert result.auc == pytest.approx(20 / 21)
    assert result.precision_20 == 1.0 and result.mean_iou == 1.0 and result.normalised_precision == 1.0


def test_known_shift_and_scaling() -> None:
    shifted = [[15.0, 20.0, 10.0, 10.0]] * 4     # half a width right: IoU 50 / 150, centre error 5 px
    result = evaluate(shifted, BOX)
    assert result.mean_iou == pytest.approx(1 / 3)
    assert result.auc == pytest.approx(7 / 21)     # thresholds 0, 0.05, ..., 0.30 are below 1/3
    assert result.precision_20 == 1.0
    assert result.precision_curve[4] == 0.0 and result.precision_curve[5] == 1.0
    doubled = [[5.0, 15.0, 20.0, 20.0]] * 4       # same centre, twice the size: IoU 1/4
    assert evaluate(doubled, BOX).mean_iou == pytest.approx(0.25)
    assert evaluate(doubled, BOX).precision_20 == 1.0


def test_missing_output_fails_and_absent_truth_is_left_out() -> None:
    nothing = [[math.nan] * 4] * 4
    result = evaluate(nothing, BOX)
    assert result.auc == 0.0 and result.precision_20 == 0.0 and result.mean_iou == 0.0
    truth = BOX[:2] + [[math.nan] * 4, [0.0, 0.0, 0.0, 0.0]]
    half = evaluate(BOX[:1] + nothing[:3], truth)
    assert half.frames == 2 and half.mean_iou == pytest.approx(0.5)
    with pytest.raises(ValueError, match='3 predicted boxes for 4'):
        evaluate(BOX[:3], BOX)


def _write_sequence(folder, count=12):
    return ProceduralSequence(21, length=count, size=(240, 320)).write(folder)


def _tool(name, *args, env=None):
    return subprocess.run([str(EXECUTABLES / name), *map(str, args)], capture_output=True, text=True,
                          timeout=300, env=env)


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_round_trip_through_tracker_node_matches_core(tmp_path, ros_env, project_checkpoint, storage):
    sequence = _write_sequence(tmp_path / 'seq')
    made = _tool('seq2bag', sequence, tmp_path / 'in', '--storage', storage, '--fps', 10)
    assert made.returncode == 0, made.stderr
    assert topics(str(tmp_path / 'in'))['/camera/image_raw'] == ('sensor_msgs/msg/Image', 12)
    parameters = {'weights': str(project_checkpoint), 'backend': 'torch', 'max_frame_age_ms': 0.0,
                  'score_threshold': 0.0, 'image_reliability': 'reliable'}
    node = start_node('tracker_node', ros_env, parameters, remaps=['image:=/camera/image_raw'])
    try:
        replay = _tool('bag_replay', tmp_path / 'in', tmp_path / 'out', '--storage', storage, env=ros_env)
    finally:
        node_output = stop_node(node)
    assert replay.returncode == 0, replay.stderr + node_output
    assert 'replayed 12 frames: 11 answered, 0 timed out' in replay.stdout

    frames, truth = [], []
    for _, _, msg, _ in read_messages(str(tmp_path / 'in'), ['/camera/image_raw', '/groundtruth']):
        if msg.__msgtype__.endswith('Image'):
            frames.append(cv2.cvtColor(msg.data.reshape(msg.height, msg.width, 3), cv2.COLOR_BGR2RGB))
        else:
            truth.append(detection_box(msg))
    out = read_messages(str(tmp_path / 'out'), ['/tracker_node/detection'])
    detections = [(stamp_ns(m), m) for _, _, m, _ in out]
    assert len(detections) == 11
    core = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
    core.init(frames[0], truth[0])
    for frame, (_, detection) in zip(frames[1:], sorted(detections, key=lambda d: d[0])):
        x, y, w, h = core.track(frame).box_xywh
        b = detection.bbox
        assert (b.center.position.x, b.center.position.y, b.size_x, b.size_y) == (x + w / 2, y + h / 2, w, h)

    evaluated = _tool('evaluate', '--bag', tmp_path / 'out', '--output', tmp_path / 'eval')
    assert evaluated.returncode == 0, evaluated.stderr
    summary = json.loads((tmp_path / 'eval' / 'summary.json').read_text())[0]
    assert summary['frames'] == sum(t is not None for t in truth)
    assert (tmp_path / 'eval' / 'out' / 'curves.png').stat().st_size > 1000
    assert 0.0 <= summary['auc'] <= 1.0 and summary['fps'] > 0


def test_malformed_inputs_give_clear_errors(tmp_path, ros_env) -> None:
    sequence = _write_sequence(tmp_path / 'seq', count=3)
    (sequence / 'groundtruth.txt').write_text('1,2,3,4\n1,2,3\n5,6,7,8\n')
    result = _tool('seq2bag', sequence, tmp_path / 'a')
    assert result.returncode == 2 and 'groundtruth.txt:2: expected 4 values' in result.stderr
    (sequence / 'groundtruth.txt').write_text('1,2,3,4\n' * 5)
    result = _tool('seq2bag', sequence, tmp_path / 'b')
    assert result.returncode == 2 and '3 frames but 5 ground-truth lines' in result.stderr

    (sequence / 'groundtruth.txt').write_text('1,2,30,40\n' * 3)
    assert _tool('seq2bag', sequence, tmp_path / 'good').returncode == 0
    evaluated = _tool('evaluate', '--bag', tmp_path / 'good', '--output', tmp_path / 'e')
    assert evaluated.returncode == 0  # ground truth but no tracker output: every frame a failure
    assert json.loads((tmp_path / 'e' / 'summary.json').read_text())[0]['auc'] == 0.0

    no_images = tmp_path / 'no_images'
    result = _tool('bag_replay', tmp_path / 'missing_bag', tmp_path / 'o1', env=ros_env)
    assert result.returncode == 2 and 'missing_bag: bag not found' in result.stderr
    from siamtpn_ros.bags.bag_io import BagWriter, build
    with BagWriter(str(no_images)) as bag:
        bag.write('/other', build('vision_msgs/msg/Detection2D'), 1)
    result = _tool('bag_replay', no_images, tmp_path / 'o2', env=ros_env)
    assert result.returncode == 2 and 'no image topic /camera/image_raw' in result.stderr
    assert '/other' in result.stderr

    truncated = tmp_path / 'truncated'
    subprocess.run(['cp', '-r', str(tmp_path / 'good'), str(truncated)], check=True)
    database = next(truncated.glob('*.db3'))
    database.write_bytes(database.read_bytes()[:2000])
    result = _tool('bag_replay', truncated, tmp_path / 'o3', env=ros_env)
    assert result.returncode == 2 and str(truncated) in result.stderr
    assert 'unreadable bag' in result.stderr or 'damaged bag' in result.stderr, result.stderr
