"""Official against robust tracker mode: the PTZ loop in simulation and the shared real sequences.

Simulation (in one process, deterministic per seed, see siamtpn_ros.ptz.simulated_loop): for each
seed a 30 s run at 15 Hz with three look-alike distractors, an occlusion, a target exit and a fast
head slew; per mode: distractor switches, visible frames without a published box on the target,
time to re-acquire after the occlusion and the exit, mean IoU, RMS centring error, and how far the
state can be trusted (TRACKING while the box is off the target, LOST while it is on it).

Real sequences (with ../shared): success AUC per mode from the first frame and from three perturbed
starts (spatial robustness), and the same two state-trust figures.

    .venv/bin/python scripts/benchmark_robust.py [--seeds 10] [--weights CKPT] [--output output/robust]
"""
import argparse
import json
import math
import os
import pathlib
import sys
import time
from typing import Dict, List

import numpy as np
from tqdm import tqdm

from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.evaluation.metrics import evaluate
from siamtpn_core.evaluation.trackers import first_boxes, STARTS
from siamtpn_core.robust import RobustTracker
from siamtpn_core.sequences import list_frames, read_groundtruth, read_rgb
from siamtpn_core.tracker import Tracker, TrackState
from siamtpn_ros.ptz.simulated_loop import iou, loop_metrics, run_loop, standard_events

SEQUENCES = pathlib.Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'sequences'


def trackers(weights: str) -> Dict[str, Tracker]:
    """Both modes over one network."""
    official = Tracker.from_checkpoint(weights)
    return {'official': official,
            'robust': RobustTracker(official.backend, official.config, official.network_config)}


def simulate(modes: Dict[str, Tracker], seeds: int) -> Dict[str, List[dict]]:
    """Run every seed in every mode."""
    out: Dict[str, List[dict]] = {mode: [] for mode in modes}
    for seed in tqdm(range(seeds), desc='simulated loop', unit='seed'):
        for mode, tracker in modes.items():
            run = run_loop(tracker, seed, events=standard_events(seed))
            out[mode].append({'seed': seed, **loop_metrics(run), 'run': run})
    return out


def real_sequences(modes: Dict[str, Tracker]) -> Dict[str, Dict[str, dict]]:
    """AUC (first-frame start and spatial robustness) and state trust per mode and sequence."""
    out: Dict[str, Dict[str, dict]] = {mode: {} for mode in modes}
    folders = sorted(p for p in SEQUENCES.iterdir() if (p / 'groundtruth.txt').is_file())
    for folder in tqdm(folders, desc='real sequences', unit='sequence'):
        frames = [read_rgb(p) for p in list_frames(str(folder / 'img'))]
        truth = np.asarray(read_groundtruth(str(folder / 'groundtruth.txt')), dtype=np.float64)
        for mode, tracker in modes.items():
            aucs, states, boxes_first, seconds = [], [], None, 0.0
            for first in first_boxes(truth[0], len(STARTS)):
                tracker.init(frames[0], first)
                began = time.perf_counter()
                results = [tracker.track(frame) for frame in frames[1:]]
                seconds += time.perf_counter() - began
                boxes = np.array([truth[0]] + [r.box_xywh for r in results])
                aucs.append(evaluate(boxes, truth).auc)
                if boxes_first is None:
                    boxes_first, states = boxes, [r.state for r in results]
            out[mode][folder.name] = {'auc': aucs[0], 'auc_robustness': float(np.mean(aucs)),
                                      'ms_per_frame': 1e3 * seconds / (len(STARTS) * (len(frames) - 1)),
                                      **state_trust(boxes_first[1:], truth[1:], states)}
    return out


def state_trust(boxes: np.ndarray, truth: np.ndarray, states: List[TrackState]) -> dict:
    """Shares of TRACKING frames off the target (IoU 0) and of LOST frames on it (IoU >= 0.3)."""
    overlap = [iou(b, t) if t[2] > 0 and t[3] > 0 else 0.0 for b, t in zip(boxes, truth)]
    tracking = [o for o, s in zip(overlap, states) if s is TrackState.TRACKING]
    lost = [o for o, s in zip(overlap, states) if s is TrackState.LOST]
    return {'tracking_while_off': sum(o == 0.0 for o in tracking) / len(tracking) if tracking else None,
            'lost_while_on': sum(o >= 0.3 for o in lost) / len(lost) if lost else None,
            'frames_tracking': len(tracking), 'frames_lost_state': len(lost)}


def mean(values) -> float:
    """Mean of the finite values (NaN when none)."""
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def simulation_table(results: Dict[str, List[dict]]) -> str:
    """Return a Markdown table of the simulated runs, one row per mode."""
    kinds = ('occlusion', 'exit', 'slew')
    rows = ['| mode | distractor switches | frames lost | ' + ' | '.join(
        f'after {kind}: s to re-acquire (median), never' for kind in kinds)
        + ' | mean IoU | RMS centring | TRACKING off target | LOST on target |', '|' + '---|' * 10]
    for mode, runs in results.items():
        total = {key: sum(r[key] for r in runs)
                 for key in ('distractor_switches', 'frames_lost', 'visible_frames')}
        means = {key: mean(r[key] for r in runs)
                 for key in ('mean_iou', 'rms_centring', 'tracking_while_off', 'lost_while_on')}
        reacquired = []
        for kind in kinds:
            times = [r['reacquire_s'][kind] for r in runs if kind in r['reacquire_s']]
            finite = [t for t in times if math.isfinite(t)]
            reacquired.append(f'{np.median(finite) if finite else math.nan:.2f}, '
                              f'{len(times) - len(finite)} / {len(times)}')
        rows.append(f'| {mode} | {total["distractor_switches"]} | {total["frames_lost"]} / '
                    f'{total["visible_frames"]} | ' + ' | '.join(reacquired)
                    + f' | {means["mean_iou"]:.3f} | {means["rms_centring"]:.3f} | '
                    f'{means["tracking_while_off"]:.3f} | {means["lost_while_on"]:.3f} |')
    return '\n'.join(rows)


def real_table(results: Dict[str, Dict[str, dict]]) -> str:
    """Return a Markdown table of the real sequences: a row per mode and sequence, then the means."""
    rows = ['| mode | sequence | AUC | AUC, 4 starts | TRACKING off target | LOST on target | ms per frame |',
            '|' + '---|' * 7]
    for mode, by_sequence in results.items():
        for name, m in list(by_sequence.items()) + [('**mean**', _means(by_sequence))]:
            rows.append(f'| {mode} | {name} | {m["auc"]:.3f} | {m["auc_robustness"]:.3f} | '
                        f'{_fmt(m["tracking_while_off"])} | {_fmt(m["lost_while_on"])} | '
                        f'{m["ms_per_frame"]:.1f} |')
    return '\n'.join(rows)


def _means(by_sequence: Dict[str, dict]) -> dict:
    keys = ('auc', 'auc_robustness', 'tracking_while_off', 'lost_while_on', 'ms_per_frame')
    return {k: mean(m[k] for m in by_sequence.values()) for k in keys}


def _fmt(value) -> str:
    return '–' if value is None or (isinstance(value, float) and math.isnan(value)) else f'{value:.3f}'


def plot(results: Dict[str, List[dict]], path: str) -> None:
    """Plot the IoU with the target over time for the first seed, both modes, events shaded."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    figure, axis = plt.subplots(figsize=(11, 4))
    for mode, runs in results.items():
        run = runs[0]['run']
        overlap = [iou(f.box, f.truth) if f.visible else np.nan for f in run.frames]
        axis.plot([f.t for f in run.frames], overlap, label=f'{mode}: IoU with the target')
    for event in results['official'][0]['run'].events:
        axis.axvspan(event.start_s, event.start_s + event.duration_s, alpha=0.12, color='k')
        axis.text(event.start_s, 1.02, event.kind, fontsize=8)
    axis.set_xlabel('time (s)')
    axis.set_ylim(0, 1.1)
    axis.legend(loc='lower left')
    axis.grid(True, alpha=0.3)
    axis.set_title('seed 0: occlusion, exit and slew shaded')
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main() -> int:
    """Run both parts and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seeds', type=int, default=10)
    parser.add_argument('--weights', default=str(DEFAULT_MODEL))
    parser.add_argument('--output', default='output/robust')
    args = parser.parse_args()
    os.makedirs(args.output, exist_ok=True)
    modes = trackers(args.weights)
    simulated = simulate(modes, args.seeds)
    print('\nsimulated PTZ loop,', args.seeds, 'seeds of 30 s (occlusion, exit, slew, 3 look-alikes):')
    print(simulation_table(simulated))
    plot(simulated, os.path.join(args.output, 'iou_seed0.png'))
    report = {'simulation': {m: [{k: v for k, v in r.items() if k != 'run'} for r in runs]
                             for m, runs in simulated.items()}}
    if SEQUENCES.is_dir():
        real = real_sequences(modes)
        print('\nreal sequences:')
        print(real_table(real))
        report['real'] = real
    else:
        print(f'\nreal sequences skipped: {SEQUENCES} not found')
    with open(os.path.join(args.output, 'robust.json'), 'w') as handle:
        json.dump(report, handle, indent=2, default=str)
    print(f'\nplot: {os.path.join(args.output, "iou_seed0.png")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
