"""compare_trackers: SiamTPN beside CSRT, KCF, MIL and NanoTrack v2 on the same sequences and metrics.

    compare_trackers --sequences ../shared/data/sequences --weights MODEL
                     [--trackers siamtpn,csrt,kcf,mil,nanotrack]
                     [--nanotrack-dir ../shared/peers/nanotrack_v2] [--output output/peers]

Every tracker runs one-pass (OPE) on every sequence, on one thread, initialised with the first
ground-truth box. Prints and writes the side-by-side table (AUC, precision@20, FPS) per tracker over all
sequences and per sequence, with success/precision plots. CSRT and KCF need the evaluation extra
(scripts/setup_eval_extra.sh); trackers that cannot run are listed with the reason.
"""
import argparse
import os
import pathlib
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np

from ..checkpoint import DEFAULT_MODEL
from ..evaluation.metrics import evaluate, iou
from ..evaluation.report import format_table, plot_curves, plot_iou_over_time, write_json
from ..evaluation.trackers import available_trackers, make_tracker, run_sequence
from ..sequences import groundtruth_array, list_frames, read_rgb, SequenceError

DEFAULT_TRACKERS = 'siamtpn,csrt,kcf,mil,nanotrack'


def load_sequence(folder: pathlib.Path):
    """Frames (RGB) and ground truth (N, 4; NaN where absent) of a sequence folder."""
    frames = [read_rgb(p) for p in list_frames(folder)]
    boxes = groundtruth_array(folder / 'groundtruth.txt')
    if len(boxes) != len(frames):
        raise SequenceError(f'{folder}: {len(frames)} frames but {len(boxes)} ground-truth lines')
    if np.isnan(boxes[0]).any():
        raise SequenceError(f'{folder}: the first frame has no ground-truth box to initialise on')
    return frames, boxes


def write_procedural_sequences(folder: pathlib.Path, count: int, length: int = 150,
                               first_seed: int = 10_000_000) -> List[pathlib.Path]:
    """Held-out procedural sequences (seeds far from any training draw) as OTB-style folders."""
    from ..synthetic import ProceduralSequence
    out, seed = [], first_seed
    while len(out) < count:
        sequence = ProceduralSequence(seed, length=length, size=(360, 480))
        seed += 1
        if sequence.frame(0).visible:  # OPE starts from a visible target
            out.append(sequence.write(folder / f'procedural_{seed - 1}', '.jpg'))
    return out


def compare(sequence_dirs: Sequence[pathlib.Path], trackers: Sequence[str], weights: str, nanotrack_dir: str,
            output: str) -> List[Dict[str, object]]:
    """Run every tracker on every sequence; write reports; returns the overall rows."""
    reasons = available_trackers(trackers, weights, nanotrack_dir)
    for name, reason in reasons.items():
        if reason:
            print(f'skipping {name}: {reason}')
    runnable = [t for t in trackers if not reasons[t]]
    pooled: Dict[str, Dict[str, list]] = {t: {'pred': [], 'truth': [], 'times': []} for t in runnable}
    per_sequence = []
    display: Dict[str, str] = {}  # tracker key -> the name it reports
    for folder in sequence_dirs:
        frames, truth = load_sequence(folder)
        print(f'{folder.name}: {len(frames)} frames', flush=True)
        results, overlaps = {}, {}
        for name in runnable:
            tracker = make_tracker(name, weights, nanotrack_dir)
            display[name] = tracker.name
            predicted, times = run_sequence(tracker, frames, tuple(truth[0]), progress=True)
            result = evaluate(predicted, truth)
            results[tracker.name] = result
            overlaps[tracker.name] = iou(predicted, np.nan_to_num(truth))
            fps = len(times) / sum(times)
            per_sequence.append({'sequence': folder.name, 'tracker': tracker.name, 'auc': result.auc,
                                 'precision_20': result.precision_20, 'fps': fps})
            pooled[name]['pred'].append(predicted)
            pooled[name]['truth'].append(truth)
            pooled[name]['times'] += times
        plot_curves(results, os.path.join(output, f'{folder.name}_curves.png'), folder.name)
        plot_iou_over_time(overlaps, os.path.join(output, f'{folder.name}_iou.png'), f'{folder.name}: IoU')
    overall, overall_results = [], {}
    for name in runnable:
        data = pooled[name]
        tracker_name = display[name]
        mean_auc = float(np.mean([r['auc'] for r in per_sequence if r['tracker'] == tracker_name]))
        mean_p20 = float(np.mean([r['precision_20'] for r in per_sequence if r['tracker'] == tracker_name]))
        pooled_result = evaluate(np.concatenate(data['pred']), np.concatenate(data['truth']))
        overall_results[tracker_name] = pooled_result
        overall.append({'tracker': tracker_name, 'auc': mean_auc, 'precision_20': mean_p20,
                        'auc_all_frames': pooled_result.auc, 'fps': len(data['times']) / sum(data['times'])})
    overall.sort(key=lambda r: -r['auc'])
    plot_curves(overall_results, os.path.join(output, 'all_sequences_curves.png'),
                'all sequences (pooled frames)')
    write_json(os.path.join(output, 'summary.json'), {'overall': overall, 'per_sequence': per_sequence,
                                                      'skipped': {k: v for k, v in reasons.items() if v}})
    table = format_table(overall, ('tracker', 'auc', 'precision_20', 'auc_all_frames', 'fps'))
    detail = format_table(per_sequence, ('sequence', 'tracker', 'auc', 'precision_20', 'fps'))
    with open(os.path.join(output, 'table.md'), 'w') as handle:
        handle.write(f'{table}\n\nPer sequence:\n\n{detail}\n')
    print(f'\n{table}\n\nper sequence:\n{detail}')
    return overall


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of `compare_trackers`."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--sequences', help='a folder of sequence folders, or one sequence')
    parser.add_argument('--procedural', type=int, default=0, metavar='N',
                        help='instead, N held-out procedural sequences (written under --output)')
    parser.add_argument('--weights', default='',
                        help='SiamTPN checkpoint (default: the shipped default model)')
    parser.add_argument('--trackers', default=DEFAULT_TRACKERS)
    parser.add_argument('--nanotrack-dir', default='', help='folder with the NanoTrack v2 ONNX files')
    parser.add_argument('--output', default='output/peers')
    args = parser.parse_args(argv)
    if args.procedural:
        folders = write_procedural_sequences(pathlib.Path(args.output) / 'sequences', args.procedural)
    elif args.sequences:
        root = pathlib.Path(args.sequences)
        folders = [root] if (root / 'groundtruth.txt').is_file() else \
            sorted(p for p in root.iterdir() if (p / 'groundtruth.txt').is_file()) if root.is_dir() else []
        if not folders:
            print(f'compare_trackers: no sequence folders (with groundtruth.txt) in {root}', file=sys.stderr)
            return 2
    else:
        parser.error('give --sequences or --procedural N')
    weights = args.weights or (str(DEFAULT_MODEL) if DEFAULT_MODEL.is_file() else '')
    os.makedirs(args.output, exist_ok=True)
    try:
        compare(folders, [t.strip() for t in args.trackers.split(',') if t.strip()], weights,
                args.nanotrack_dir, args.output)
    except SequenceError as exc:
        print(f'compare_trackers: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('compare_trackers: interrupted', file=sys.stderr)
        return 130
    return 0


if __name__ == '__main__':
    sys.exit(main())
