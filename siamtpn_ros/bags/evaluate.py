"""evaluate: one-pass evaluation of tracker output against ground truth, from bags or results files.

    ros2 run siamtpn_ros evaluate --bag REPLAY_BAG [--bag ...] --output DIR
    ros2 run siamtpn_ros evaluate --results RESULTS.txt --groundtruth groundtruth.txt --output DIR

A replay bag (bag_replay's output) holds /groundtruth, <node>/detection, <node>/timing and <node>/init;
detections are matched to ground truth by header stamp, the frame the target was set on counts with
its given box, and frames without a detection count as failures. Writes, per sequence, JSON and PNG
(success and precision curves, IoU over time), and a combined table (table.md, summary.json).
"""
import argparse
import math
import os
import sys
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from siamtpn_core.evaluation.metrics import evaluate, iou, valid_truth
from siamtpn_core.evaluation.report import format_table, plot_curves, plot_iou_over_time, write_json
from siamtpn_core.sequences import groundtruth_array, SequenceError
from .bag_io import BagError, detection_box, read_messages, stamp_ns

NAN_BOX = (math.nan,) * 4
COLUMNS = ('sequence', 'frames', 'auc', 'precision_20', 'normalised_precision', 'mean_iou', 'fps',
           'latency_p50_ms', 'latency_p95_ms', 'dropped_frames')


def boxes_from_bag(path: str, node: str = 'tracker_node') -> Tuple[np.ndarray, np.ndarray, Dict[str, float]]:
    """Ground truth and tracker boxes, frame by frame, and timing statistics from a replay bag."""
    truth: Dict[int, tuple] = {}
    detections: Dict[int, tuple] = {}
    timings: List[Dict[str, str]] = []
    topics = ['/groundtruth', f'/{node}/detection', f'/{node}/init', f'/{node}/timing']
    for topic, _, msg, _ in read_messages(path, topics, required=['/groundtruth']):
        if topic == '/groundtruth':
            truth[stamp_ns(msg)] = detection_box(msg) or NAN_BOX
        elif topic.endswith('/timing'):
            timings.append({kv.key: kv.value for kv in msg.status[0].values})
        else:
            box = detection_box(msg)
            if box is not None:
                detections[stamp_ns(msg)] = box
    order = sorted(truth)
    return (np.asarray([truth[s] for s in order]), np.asarray([detections.get(s, NAN_BOX) for s in order]),
            timing_statistics(timings))


def timing_statistics(timings: Sequence[Dict[str, str]]) -> Dict[str, float]:
    """Tracker FPS (from the median step), latency p50/p95 and dropped frames, over tracked frames.

    The node's `dropped_frames` counts from its start; the frames dropped while tracking are the
    difference between the last and the first tracked timing (`run_analysis.summarize` counts from the
    first tracked timing to the run's last; the two agree on a run that ends tracking). A node that
    restarted within the bag counts from zero again: never below zero here.
    """
    tracked = [t for t in timings if t.get('state') not in (None, 'IDLE')]
    if not tracked:
        return {}
    total = np.asarray([float(t['total_ms']) for t in tracked])
    latency = np.asarray([float(t['latency_ms']) for t in tracked if t.get('latency_ms') not in ('', None)])
    dropped = max(0, int(tracked[-1].get('dropped_frames', 0)) - int(tracked[0].get('dropped_frames', 0)))
    stats = {'fps': float(1000.0 / np.median(total)), 'step_p50_ms': float(np.median(total)),
             'dropped_frames': dropped}
    if latency.size:
        stats.update(latency_p50_ms=float(np.percentile(latency, 50)),
                     latency_p95_ms=float(np.percentile(latency, 95)))
    return stats


def boxes_from_files(results: str, groundtruth: str) -> Tuple[np.ndarray, np.ndarray]:
    """Ground truth and results (OTB text files; missing or NaN lines are no output)."""
    truth, predicted = groundtruth_array(groundtruth), groundtruth_array(results)
    if len(predicted) > len(truth):
        raise SequenceError(f'{results}: {len(predicted)} boxes for {len(truth)} ground-truth frames')
    missing = np.full((len(truth) - len(predicted), 4), np.nan)
    return truth, np.concatenate([predicted, missing])


def report_sequence(name: str, truth: np.ndarray, predicted: np.ndarray, stats: Dict[str, float],
                    output: str) -> Dict[str, object]:
    """Evaluate one sequence and write its JSON and plots; returns its table row."""
    result = evaluate(predicted, truth)
    folder = os.path.join(output, name)
    os.makedirs(folder, exist_ok=True)
    keep = valid_truth(truth)
    overlaps = np.where(keep, iou(predicted, truth), np.nan)
    per_frame = [None if math.isnan(v) else v for v in overlaps]
    write_json(os.path.join(folder, 'ope.json'), {'sequence': name, **result.summary(), **stats,
                                                  'success_curve': result.success_curve,
                                                  'precision_curve': result.precision_curve,
                                                  'iou_per_frame': per_frame})
    plot_curves({name: result}, os.path.join(folder, 'curves.png'), name)
    plot_iou_over_time({name: np.nan_to_num(overlaps)}, os.path.join(folder, 'iou.png'),
                       f'{name}: IoU per frame')
    return {'sequence': name, **result.summary(), **stats}


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of `ros2 run siamtpn_ros evaluate`."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--bag', action='append', default=[], help='a replay bag (repeat for many)')
    parser.add_argument('--results', action='append', default=[], help='an OTB results file')
    parser.add_argument('--groundtruth', action='append', default=[], help='its groundtruth.txt')
    parser.add_argument('--node', default='tracker_node')
    parser.add_argument('--output', default='output/evaluation')
    args = parser.parse_args(argv)
    if len(args.results) != len(args.groundtruth) or not (args.bag or args.results):
        parser.error('give --bag, or --results with one --groundtruth each')
    rows = []
    try:
        for path in args.bag:
            truth, predicted, stats = boxes_from_bag(path, args.node)
            rows.append(report_sequence(os.path.basename(os.path.normpath(path)), truth, predicted, stats,
                                        args.output))
        for results, groundtruth in zip(args.results, args.groundtruth):
            truth, predicted = boxes_from_files(results, groundtruth)
            name = os.path.splitext(os.path.basename(results))[0]
            rows.append(report_sequence(name, truth, predicted, {}, args.output))
    except (BagError, SequenceError, ValueError) as exc:
        print(f'evaluate: {exc}', file=sys.stderr)
        return 2
    table = format_table(rows, COLUMNS)
    with open(os.path.join(args.output, 'table.md'), 'w') as handle:
        handle.write(table + '\n')
    write_json(os.path.join(args.output, 'summary.json'), rows)
    print(table)
    return 0


if __name__ == '__main__':
    sys.exit(main())
