"""compare_trackers: SiamTPN beside CSRT, KCF, MIL and NanoTrack v2 on the same sequences and metrics.

    compare_trackers --sequences ../shared/data/sequences [--weights [LABEL=]CKPT ...]
                     [--trackers siamtpn,csrt,kcf,mil,nanotrack] [--backend torch]
                     [--precision fp32[,int8]] [--starts 4] [--nanotrack-dir ../shared/peers/nanotrack_v2]
                     [--output output/peers]

Every tracker runs one-pass (OPE) on every sequence, on one thread, initialised with the first
ground-truth box; 'siamtpn' runs once per checkpoint given to --weights (default: the shipped model) and
per precision given to --precision. Prints and writes the side-by-side table (AUC, precision@20, FPS) per
tracker over all sequences and per sequence, with success/precision plots. With --starts N each tracker
also runs from N - 1 shifted and scaled first boxes, and `auc_starts` is the mean AUC over all N starts
(one start's AUC swings with any small change of the network's outputs; the mean is steadier). CSRT and
KCF need the evaluation extra (scripts/setup_eval_extra.sh); trackers that cannot run are listed with
the reason.
"""
import argparse
import functools
import itertools
import os
import pathlib
import sys
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from ..checkpoint import DEFAULT_MODEL
from ..evaluation.metrics import evaluate, iou
from ..evaluation.report import format_table, plot_curves, plot_iou_over_time, write_json
from ..evaluation.trackers import (available_trackers, first_boxes, make_tracker, run_sequence,
                                   SequenceTracker, STARTS)
from ..robust import RobustConfig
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


def tracker_factories(trackers: Sequence[str], weights: Sequence[Tuple[str, str]], nanotrack_dir: str,
                      modes: Sequence[str] = ('official',), precisions: Sequence[str] = ('fp32',),
                      robust: Optional[RobustConfig] = None,
                      **settings: object) -> Dict[str, Callable[[], SequenceTracker]]:
    """Key -> factory for every tracker to run; 'siamtpn': one entry per checkpoint, mode, precision.

    `robust` (the robust mode's settings) goes to the robust mode's trackers only.
    """
    factories: Dict[str, Callable[[], SequenceTracker]] = {}
    for name in trackers:
        if name != 'siamtpn':
            factories[name] = functools.partial(make_tracker, name, nanotrack_dir=nanotrack_dir)
            continue
        single = len(weights) == 1
        for (label, path), mode, precision in itertools.product(weights or [('', '')], modes, precisions):
            parts = ('' if single else label, '' if mode == 'official' else mode,
                     precision if len(precisions) > 1 else '')
            label = ' '.join(part for part in parts if part)
            extra = {'robust': robust} if robust is not None and mode == 'robust' else {}
            factories[f'siamtpn:{label}' if label else 'siamtpn'] = functools.partial(
                make_tracker, 'siamtpn', path, label=label, mode=mode, precision=precision, **extra,
                **settings)
    return factories


def compare(sequence_dirs: Sequence[pathlib.Path], factories: Dict[str, Callable[[], SequenceTracker]],
            output: str, starts: int = 1) -> List[Dict[str, object]]:
    """Run every tracker on every sequence from `starts` first boxes; write reports; return the rows."""
    reasons = available_trackers(factories)
    for name, reason in reasons.items():
        if reason:
            print(f'skipping {name}: {reason}')
    runnable = [t for t in factories if not reasons[t]]
    pooled: Dict[str, Dict[str, list]] = {t: {'pred': [], 'truth': [], 'times': []} for t in runnable}
    per_sequence = []
    display: Dict[str, str] = {}  # tracker key -> the name it reports
    for folder in sequence_dirs:
        frames, truth = load_sequence(folder)
        print(f'{folder.name}: {len(frames)} frames', flush=True)
        results, overlaps = {}, {}
        for name in runnable:
            tracker = factories[name]()
            display[name] = tracker.name
            true_start, *other_starts = first_boxes(truth[0], starts)
            predicted, times = run_sequence(tracker, frames, true_start, progress=True)
            result = evaluate(predicted, truth)
            aucs = [result.auc]
            for start in other_starts:
                boxes, more = run_sequence(tracker, frames, start, progress=True)
                aucs.append(evaluate(boxes, truth).auc)
                times += more
            results[tracker.name] = result
            overlaps[tracker.name] = iou(predicted, np.nan_to_num(truth))
            fps = len(times) / sum(times)
            per_sequence.append({'sequence': folder.name, 'tracker': tracker.name, 'auc': result.auc,
                                 'auc_starts': float(np.mean(aucs)), 'precision_20': result.precision_20,
                                 'fps': fps})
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
        mean_starts = float(np.mean([r['auc_starts'] for r in per_sequence if r['tracker'] == tracker_name]))
        pooled_result = evaluate(np.concatenate(data['pred']), np.concatenate(data['truth']))
        overall_results[tracker_name] = pooled_result
        overall.append({'tracker': tracker_name, 'auc': mean_auc, 'auc_starts': mean_starts,
                        'precision_20': mean_p20,
                        'auc_all_frames': pooled_result.auc, 'fps': len(data['times']) / sum(data['times'])})
    overall.sort(key=lambda r: -r['auc'])
    plot_curves(overall_results, os.path.join(output, 'all_sequences_curves.png'),
                'all sequences (pooled frames)')
    write_json(os.path.join(output, 'summary.json'), {'overall': overall, 'per_sequence': per_sequence,
                                                      'skipped': {k: v for k, v in reasons.items() if v}})
    with_starts = ('auc_starts',) if starts > 1 else ()
    table = format_table(overall, ('tracker', 'auc', *with_starts, 'precision_20', 'auc_all_frames', 'fps'))
    detail = format_table(per_sequence, ('sequence', 'tracker', 'auc', *with_starts, 'precision_20', 'fps'))
    with open(os.path.join(output, 'table.md'), 'w') as handle:
        handle.write(f'{table}\n\nPer sequence:\n\n{detail}\n')
    print(f'\n{table}\n\nper sequence:\n{detail}')
    return overall


def parse_weights(spec: str) -> Tuple[str, str]:
    """'LABEL=PATH' or 'PATH' (labelled by the file name without its extension) to (label, path)."""
    label, _, path = spec.rpartition('=')
    path = path or spec
    return label or pathlib.Path(path).name.split('.')[0], path


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of `compare_trackers`."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--sequences', help='a folder of sequence folders, or one sequence')
    parser.add_argument('--procedural', type=int, default=0, metavar='N',
                        help='instead, N held-out procedural sequences (written under --output)')
    parser.add_argument('--weights', nargs='+', default=[], metavar='[LABEL=]CKPT',
                        help='SiamTPN checkpoints, each run as its own tracker (default: the shipped model)')
    parser.add_argument('--backend', default='torch', help='SiamTPN inference backend')
    parser.add_argument('--precision', default='fp32',
                        help='SiamTPN inference precisions, comma separated (fp32, bf16, int8, auto)')
    parser.add_argument('--starts', type=int, default=1, choices=range(1, len(STARTS) + 1),
                        help='first boxes per sequence: the true one, then shifted and scaled ones')
    parser.add_argument('--trackers', default=DEFAULT_TRACKERS)
    parser.add_argument('--tracker-modes', default='official',
                        help='SiamTPN tracker modes, comma separated: official, robust')
    parser.add_argument('--robust', nargs='*', default=[], metavar='NAME=VALUE',
                        help='robust-mode settings to change (RobustConfig fields), e.g. own_slack=none')
    parser.add_argument('--nanotrack-dir', default='', help='folder with the NanoTrack v2 ONNX files')
    parser.add_argument('--output', default='output/peers')
    args = parser.parse_args(argv)
    try:
        robust = RobustConfig.with_settings(args.robust)
    except ValueError as exc:
        parser.error(str(exc))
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
    weights = [parse_weights(spec) for spec in args.weights] or [('default', str(DEFAULT_MODEL))]
    names = [t.strip() for t in args.trackers.split(',') if t.strip()]
    modes = [m.strip() for m in args.tracker_modes.split(',') if m.strip()]
    precisions = [p.strip() for p in args.precision.split(',') if p.strip()]
    factories = tracker_factories(names, weights, args.nanotrack_dir, modes, precisions, robust,
                                  backend=args.backend)
    os.makedirs(args.output, exist_ok=True)
    try:
        compare(folders, factories, args.output, args.starts)
    except SequenceError as exc:
        print(f'compare_trackers: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('compare_trackers: interrupted', file=sys.stderr)
        return 130
    return 0


if __name__ == '__main__':
    sys.exit(main())
