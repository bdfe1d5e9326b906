"""Bag tools: OPE metrics by hand, clear errors for bad input (the round trip: test_bag_replay_node.py)."""
import json
import math
import subprocess

import pytest

from ros_harness import bag_test_sequence, run_tool
from siamtpn_core.evaluation.metrics import evaluate
from siamtpn_ros.bags.evaluate import timing_statistics
from siamtpn_ros.bags.run_analysis import RunRecord, summarize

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


def test_malformed_inputs_give_clear_errors(tmp_path, ros_env) -> None:
    sequence = bag_test_sequence(tmp_path / 'seq', count=3)
    (sequence / 'groundtruth.txt').write_text('1,2,3,4\n1,2,3\n5,6,7,8\n')
    result = run_tool('seq2bag', sequence, tmp_path / 'a')
    assert result.returncode == 2 and 'groundtruth.txt:2: expected 4 values' in result.stderr
    (sequence / 'groundtruth.txt').write_text('1,2,3,4\n' * 5)
    result = run_tool('seq2bag', sequence, tmp_path / 'b')
    assert result.returncode == 2 and '3 frames but 5 ground-truth lines' in result.stderr

    (sequence / 'groundtruth.txt').write_text('1,2,30,40\n' * 3)
    assert run_tool('seq2bag', sequence, tmp_path / 'good').returncode == 0
    evaluated = run_tool('evaluate', '--bag', tmp_path / 'good', '--output', tmp_path / 'e')
    assert evaluated.returncode == 0  # ground truth but no tracker output: every frame a failure
    assert json.loads((tmp_path / 'e' / 'summary.json').read_text())[0]['auc'] == 0.0

    no_images = tmp_path / 'no_images'
    result = run_tool('bag_replay', tmp_path / 'missing_bag', tmp_path / 'o1', env=ros_env)
    assert result.returncode == 2 and 'missing_bag: bag not found' in result.stderr
    from siamtpn_ros.bags.bag_io import BagWriter, build
    with BagWriter(str(no_images)) as bag:
        bag.write('/other', build('vision_msgs/msg/Detection2D'), 1)
    result = run_tool('bag_replay', no_images, tmp_path / 'o2', env=ros_env)
    assert result.returncode == 2 and 'no image topic /camera/image_raw' in result.stderr
    assert '/other' in result.stderr

    truncated = tmp_path / 'truncated'
    subprocess.run(['cp', '-r', str(tmp_path / 'good'), str(truncated)], check=True)
    database = next(truncated.glob('*.db3'))
    database.write_bytes(database.read_bytes()[:2000])
    result = run_tool('bag_replay', truncated, tmp_path / 'o3', env=ros_env)
    assert result.returncode == 2 and str(truncated) in result.stderr
    assert 'unreadable bag' in result.stderr or 'damaged bag' in result.stderr, result.stderr


def test_evaluate_and_run_summary_count_the_frames_dropped_while_tracking_alike() -> None:
    states = ['IDLE', 'IDLE', 'TRACKING', 'TRACKING', 'UNCERTAIN', 'TRACKING']
    dropped = [2, 3, 3, 4, 4, 6]  # the node's count from its start: 3 before tracking, 3 while
    timings = [{'state': s, 'dropped_frames': str(d), 'total_ms': '10.0', 'latency_ms': '12.0'}
               for s, d in zip(states, dropped)]
    run = RunRecord(frames=list(range(len(states))), timings=dict(enumerate(timings)), init_stamp=1)
    assert timing_statistics(timings)['dropped_frames'] == 3
    assert summarize(run)['dropped_frames'] == 3


def test_the_run_summary_counts_switches_and_frames_followed_off_the_target() -> None:
    target, elsewhere = (100.0, 100.0, 40.0, 40.0), (300.0, 100.0, 40.0, 40.0)
    states = ['TRACKING', 'TRACKING', 'TRACKING', 'UNCERTAIN', 'TRACKING', 'TRACKING', 'LOST', 'TRACKING']
    boxes = [target, elsewhere, elsewhere, elsewhere, elsewhere, target, elsewhere, target]
    truth = [target] * 7 + [None]   # the last frame: the target out of sight, yet TRACKING
    run = RunRecord(frames=list(range(8)), truth=dict(enumerate(truth)),
                    detections={i: (b, 0.9) for i, b in enumerate(boxes)},
                    timings={i: {'state': s, 'total_ms': '10.0'} for i, s in enumerate(states)},
                    init_stamp=-1)
    summary = summarize(run)
    assert (summary['switches'], summary['frames_tracking_off_target']) == (3, 4)
    assert 'rms_centring_error' not in summary   # no images: no image size, no centre to measure from
    assert 'switches' not in summarize(RunRecord(frames=[0], timings={0: {'state': 'TRACKING',
                                                                          'total_ms': '1'}}, init_stamp=-1))
