#!/usr/bin/env python3
"""Score a training run's checkpoints on the validation set: the shared sequences plus held-out tracks.

    .venv/bin/python scripts/validate_checkpoints.py --run runs/x --epochs 8 10 12 \
        --sequences ../shared/data/sequences --sequences ~/siamtpn_data/validation --modes robust

Each checkpoint is scored as `last` (its weights), `ema` (the moving average it holds, if any) and
`swaK` (the mean of its weights and those of the K - 1 epochs before it), as `--variants` says.
Prints the mean success AUC and precision@20 per part and over all sequences, one thread, torch
backend, and writes
`validation.json` in the run folder: pick the checkpoint by the mean over all, not by one part.
"""
import argparse
import json
import os
import pathlib
import sys
import tempfile
from typing import Dict, List, Sequence

import numpy as np

from siamtpn_core.cli.compare_trackers import load_sequence
from siamtpn_core.evaluation.metrics import evaluate
from siamtpn_core.evaluation.trackers import first_boxes, run_sequence, SiamTPNSequenceTracker, STARTS
from siamtpn_core.training.trainer import CHECKPOINT_PATTERN, export_model


def sequence_folders(root: str) -> List[pathlib.Path]:
    """List the sequence folders (with groundtruth.txt) of `root`."""
    path = pathlib.Path(root).expanduser()
    return sorted(p for p in path.iterdir() if (p / 'groundtruth.txt').is_file())


def score(weights: str, parts: Dict[str, List[pathlib.Path]], modes: Sequence[str], backend: str = 'torch',
          starts: int = 1) -> Dict[str, dict]:
    """{mode: {part: {'auc', 'precision_20', 'per_sequence'}}} for one deployable checkpoint.

    With `starts` > 1 a sequence's AUC and precision are the means over that many first boxes (the true
    one, then compare_trackers' shifted and scaled ones): one start's AUC swings by 0.2 or more with a
    small change of the weights.
    """
    out: Dict[str, dict] = {}
    for mode in modes:
        out[mode] = {}
        for part, folders in parts.items():
            rows = {}
            for folder in folders:
                frames, truth = load_sequence(folder)
                tracker = SiamTPNSequenceTracker(weights, mode=mode, backend=backend, precision='fp32')
                results = []
                for first in first_boxes(truth[0], starts):
                    predicted, _ = run_sequence(tracker, frames, first, progress=False)
                    results.append(evaluate(predicted, truth))
                rows[folder.name] = (float(np.mean([r.auc for r in results])),
                                     float(np.mean([r.precision_20 for r in results])))
            out[mode][part] = {'auc': float(np.mean([r[0] for r in rows.values()])),
                               'precision_20': float(np.mean([r[1] for r in rows.values()])),
                               'per_sequence': rows}
        all_rows = [r for p in out[mode].values() for r in p['per_sequence'].values()]
        out[mode]['all'] = {'auc': float(np.mean([r[0] for r in all_rows])),
                            'precision_20': float(np.mean([r[1] for r in all_rows]))}
    return out


def record_result(path: str, key: str, scored: dict) -> None:
    """Add one checkpoint's scores to the run's validation.json, read afresh.

    Read just before the write, so that validations of other epochs running beside this one keep theirs.
    """
    results = json.loads(pathlib.Path(path).read_text()) if os.path.isfile(path) else {}
    results[key] = scored
    with open(path, 'w') as handle:
        json.dump(results, handle, indent=1)


def main(argv: Sequence[str] = None) -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--run', required=True, help='training run folder (holds checkpoints/)')
    parser.add_argument('--epochs', type=int, nargs='+', required=True)
    parser.add_argument('--sequences', action='append', required=True, help='a folder of sequences (a part)')
    parser.add_argument('--modes', default='robust', help='tracker modes, comma separated')
    parser.add_argument('--variants', default='last,ema',
                        help='weights to score: last, ema, swa2, swa3, ...')
    parser.add_argument('--backend', default='torch', help='inference backend (fp32, one thread)')
    parser.add_argument('--starts', type=int, default=1, choices=range(1, len(STARTS) + 1),
                        help='first boxes per sequence (see compare_trackers --starts)')
    parser.add_argument('--tag', default='', help="suffix of the results' keys (epoch:variant[:tag])")
    args = parser.parse_args(argv)
    parts = {pathlib.Path(s).name: sequence_folders(s) for s in args.sequences}
    modes = [m for m in args.modes.split(',') if m]
    results_path = os.path.join(args.run, 'validation.json')
    with tempfile.TemporaryDirectory() as scratch:
        for epoch in args.epochs:
            checkpoint = os.path.join(args.run, 'checkpoints', CHECKPOINT_PATTERN.format(epoch=epoch))
            for variant in args.variants.split(','):
                weights = os.path.join(scratch, f'{epoch}_{variant}.pt')
                span = int(variant[3:]) if variant.startswith('swa') else 1
                earlier = [os.path.join(args.run, 'checkpoints', CHECKPOINT_PATTERN.format(epoch=e))
                           for e in range(epoch - span + 1, epoch)]
                try:
                    export_model(checkpoint, weights, averaged=variant == 'ema', average_with=earlier)
                except ValueError as exc:
                    print(f'epoch {epoch} {variant}: {exc}')
                    continue
                scored = score(weights, parts, modes, args.backend, args.starts)
                scored['settings'] = {'backend': args.backend, 'starts': args.starts}
                key = f'{epoch}:{variant}' + (f':{args.tag}' if args.tag else '')
                line = '  '.join(mode + ' ' + ' '.join(f'{part} {v["auc"]:.3f}'
                                                       for part, v in scored[mode].items())
                                 for mode in modes)
                print(f'epoch {epoch:3d} {variant:4s}  {line}', flush=True)
                record_result(results_path, key, scored)
    return 0


if __name__ == '__main__':
    sys.exit(main())
