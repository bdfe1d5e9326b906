"""Look-alike switches of the robust tracker, counted and explained, in the PTZ loop.

Two worlds, both in one process (siamtpn_ros.ptz.simulated_loop, deterministic per seed):
- the procedural world: per seed a 30 s run at 15 Hz with three look-alikes (the target's shape in
  other colours), an occlusion, an exit and a head slew, as benchmark_robust.py runs it;
- the digital PTZ over each shared sequence large enough for its window (the head follows the
  tracker's box through a window into the recording; no events).

A switch is the onset of TRACKING while the box is off the true target. For each, what the tracker
weighed when it took the wrong peak (siamtpn_ros.ptz.switch_audit): both peaks' scores, colour
likeness and motion gates, the distance from the motion prediction, the state, the rule that chose the
wrong peak and the state checks that passed it as TRACKING.

The default seeds, 1000-1049, are the evaluation range: tune on others (`--seeds 0-49`).

    .venv/bin/python scripts/benchmark_lookalikes.py [--seeds 1000-1049] [--sequences DIR] [--output DIR]
"""
import argparse
import collections
import dataclasses
import json
import math
import os
import pathlib
import sys
import time
from typing import Dict, List, Sequence

import numpy as np
from tqdm import tqdm

from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.robust import RobustConfig, RobustTracker
from siamtpn_core.tracker import TrackState
from siamtpn_ros.ptz.ptz_scene import CameraModel
from siamtpn_ros.ptz.simulated_loop import loop_metrics, LoopRun, run_loop, standard_events
from siamtpn_ros.ptz.switch_audit import CAUSES, find_switches, switch_record
from siamtpn_ros.ptz.video_world import windowed_worlds

EVALUATION_SEEDS = '1000-1049'
SEQUENCES = pathlib.Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'sequences'
SEQUENCE_FPS = 10.0


def parse_seeds(text: str) -> List[int]:
    """`A-B` (inclusive) or comma-separated seeds, or both: `0-9,20`."""
    seeds = []
    for part in filter(None, (p.strip() for p in text.split(','))):
        low, _, high = part.partition('-')
        seeds += list(range(int(low), int(high) + 1)) if high else [int(low)]
    if not seeds:
        raise ValueError(f'no seeds in {text!r}')
    return seeds


def audit(name: str, run: LoopRun) -> dict:
    """One run's figures and its switches."""
    metrics = loop_metrics(run)
    tracking = [f for f in run.frames if f.state is TrackState.TRACKING]
    switches = find_switches(run)
    return {'name': name, 'frames': len(run.frames), 'frames_tracking': len(tracking),
            'frames_tracking_off': sum(s.frames_off for s in switches),
            'distractor_switches': metrics['distractor_switches'],
            'mean_iou': metrics['mean_iou'], 'switches': switches}


def procedural(tracker: RobustTracker, seeds: Sequence[int]) -> List[dict]:
    """Run the procedural loop on every seed."""
    return [audit(f'seed {seed}', run_loop(tracker, seed, events=standard_events(seed)))
            for seed in tqdm(seeds, desc='procedural loop', unit='seed')]


def digital_ptz(tracker: RobustTracker, root: str) -> List[dict]:
    """Run the digital PTZ over each recording under `root`."""
    worlds = windowed_worlds(root, (), CameraModel(640, 360, 60.0))
    out = []
    for name, world in tqdm(worlds.items(), desc='digital PTZ', unit='sequence'):
        seconds = len(world) / SEQUENCE_FPS
        out.append(audit(name, run_loop(tracker, 0, seconds=seconds, rate_hz=SEQUENCE_FPS, world=world)))
    return out


def summary(runs: List[dict]) -> dict:
    """Totals over runs: switches, the share of TRACKING frames off the target, causes."""
    switches = [s for r in runs for s in r['switches']]
    tracking = sum(r['frames_tracking'] for r in runs)
    return {'runs': len(runs), 'switches': len(switches),
            'onto_look_alike': sum(s.onto == 'look-alike' for s in switches),
            'runs_with_switch': sum(bool(r['switches']) for r in runs),
            'distractor_switches': sum(r['distractor_switches'] for r in runs),
            'tracking_off_share': (sum(r['frames_tracking_off'] for r in runs) / tracking) if tracking
            else None,
            'mean_iou': float(np.nanmean([r['mean_iou'] for r in runs])) if runs else None,
            'causes': dict(collections.Counter(s.cause for s in switches)),
            'state_checks': dict(collections.Counter(s.state_checks for s in switches))}


def summary_table(results: Dict[str, dict]) -> str:
    """Markdown: a row per world."""
    rows = ['| world | runs | switches (onto a look-alike) | runs with a switch | TRACKING off target '
            '| mean IoU | causes |', '|' + '---|' * 7]
    for world, s in results.items():
        causes = ', '.join(f'{c} {s["causes"][c]}' for c in CAUSES if c in s['causes']) or '–'
        share = '–' if s['tracking_off_share'] is None else f'{100 * s["tracking_off_share"]:.1f} %'
        rows.append(f'| {world} | {s["runs"]} | {s["switches"]} ({s["onto_look_alike"]}) | '
                    f'{s["runs_with_switch"]} | {share} | {s["mean_iou"]:.3f} | {causes} |')
    return '\n'.join(rows)


def switch_table(runs: List[dict], limit: int = 40) -> str:
    """Markdown: a row per switch (the first `limit`)."""
    rows = ['| run | t s | onto | cause | frames off | taken: score, colour, rival colour, gate '
            '| target peak: score, colour, gate | jump (sides) | at TRACKING: score, colour, rival colour '
            '| target model: taken, target | chroma: taken, target | state checks passed |',
            '|' + '---|' * 12]
    listed = [(r['name'], s) for r in runs for s in r['switches']][:limit]
    for name, s in listed:
        rows.append(f'| {name} | {s.t:.1f} | {s.onto} | {s.cause} | {s.frames_off} | '
                    f'{_f(s.taken_score)}, {_f(s.taken_similarity)}, {_f(s.taken_rival_similarity)}, '
                    f'{_f(s.taken_gate)} | {_f(s.target_score)}, {_f(s.target_similarity)}, '
                    f'{_f(s.target_gate)} | {_f(s.jump_sides)} | {_f(s.onset_score)}, '
                    f'{_f(s.onset_similarity)}, {_f(s.onset_rival_similarity)} | '
                    f'{_f(s.taken_learnt)}, {_f(s.target_learnt)} | '
                    f'{_f(s.taken_tint)}, {_f(s.target_tint)} | '
                    f'{s.state_checks or "–"} |')
    return '\n'.join(rows)


def _f(value: float) -> str:
    return '–' if value is None or math.isnan(value) else f'{value:.2f}'


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', default=EVALUATION_SEEDS,
                        help=f'procedural seeds, A-B or a comma list (default {EVALUATION_SEEDS}, the '
                             'evaluation range)')
    parser.add_argument('--sequences', default=str(SEQUENCES),
                        help='recordings for the digital PTZ (empty: none)')
    parser.add_argument('--weights', default=str(DEFAULT_MODEL))
    parser.add_argument('--backend', default='openvino')
    parser.add_argument('--output', default='output/lookalikes')
    parser.add_argument('--robust', nargs='*', default=[], metavar='NAME=VALUE',
                        help='robust-mode settings to change (RobustConfig fields), e.g. min_similarity=0.7')
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        seeds, robust = parse_seeds(args.seeds), RobustConfig.with_settings(args.robust)
    except ValueError as exc:
        print(f'benchmark_lookalikes: {exc}', file=sys.stderr)
        return 2
    tracker = RobustTracker.from_checkpoint(args.weights, backend=args.backend, threads=1, robust=robust)
    began = time.perf_counter()
    worlds = {'procedural': procedural(tracker, seeds)}
    if args.sequences and os.path.isdir(args.sequences):
        worlds['digital PTZ'] = digital_ptz(tracker, args.sequences)
    elif args.sequences:
        print(f'  {args.sequences} is absent: the digital PTZ part is left out')
    results = {world: summary(runs) for world, runs in worlds.items()}
    os.makedirs(args.output, exist_ok=True)
    with open(os.path.join(args.output, 'lookalikes.json'), 'w') as handle:
        json.dump({'seeds': args.seeds, 'weights': args.weights, 'backend': args.backend,
                   'robust': dataclasses.asdict(robust),
                   'summary': results,
                   'runs': {w: [{**{k: v for k, v in r.items() if k != 'switches'},
                                 'switches': [switch_record(s) for s in r['switches']]} for r in runs]
                            for w, runs in worlds.items()}}, handle, indent=1)
    text = summary_table(results) + '\n\n' + '\n\n'.join(
        f'**{world}**\n\n' + switch_table(runs) for world, runs in worlds.items())
    with open(os.path.join(args.output, 'lookalikes.md'), 'w') as handle:
        handle.write(text + '\n')
    print(text)
    print(f'\nseeds {args.seeds}; {time.perf_counter() - began:.0f} s; written to {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
