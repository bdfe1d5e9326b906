"""PTZ closed loop with a ground-truth oracle: settling time and centring error for a slow and a fast target.

Runs ptz_sim_node + ptz_controller_node (config/ptz.yaml defaults) over DDS with the simulator's true
box fed back as the detection, so the control loop is judged apart from the network. Writes one PNG of
centring error and commands per run, and prints a table.

    .venv/bin/python scripts/ptz_closed_loop.py [--seconds 30] [--output output/ptz_closed_loop]

With --sequences, the loop runs instead on the digital PTZ camera over each recorded sequence there
that is large enough for the window (../shared/data/sequences by default): once with the ground truth
as the detection (the controller alone) and once with tracker_node in the loop (the whole system).
It reports the centring error, the share of frames with the target inside the window and the zoom,
writes one plot per sequence and prints the table as Markdown.

    .venv/bin/python scripts/ptz_closed_loop.py --sequences [DIR] [--only uav_boat1] [--seconds 30]
"""
import argparse
import json
import os
import pathlib
import sys
from typing import Dict

from siamtpn_ros.ptz.closed_loop import centring_metrics, plot_closed_loop, run_oracle_loop
from siamtpn_ros.common.launching import isolated_ros_environment
from siamtpn_ros.ptz.ptz_scene import CameraModel
from siamtpn_ros.ptz.sequence_loop import (DETECTORS, plot_sequence_runs, recorded_frames, run_sequence_loop,
                                           sequence_metrics, sim_parameters)
from siamtpn_ros.ptz.video_world import windowed_worlds

RUNS = {'slow': 1.0, 'fast': 2.5}
SHARED_SEQUENCES = pathlib.Path(__file__).resolve().parent.parent.parent / 'shared' / 'data' / 'sequences'
CAMERA = CameraModel(640, 360, 60.0)


def main() -> int:
    """Run both targets and report."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=30.0, help='length of each run')
    parser.add_argument('--output', default='output/ptz_closed_loop')
    parser.add_argument('--seed', type=int, default=3)
    parser.add_argument('--sequences', nargs='?', const=str(SHARED_SEQUENCES), metavar='DIR',
                        help='run on the recordings in DIR instead (default: ../shared/data/sequences)')
    parser.add_argument('--only', nargs='+', metavar='NAME', help='with --sequences: just these')
    parser.add_argument('--fps', type=float, default=10.0, help='with --sequences: their frame rate')
    parser.add_argument('--detectors', nargs='+', choices=DETECTORS, default=list(DETECTORS))
    parser.add_argument('--tracker-parameters', nargs='+', default=[], metavar='NAME=VALUE',
                        help='with --sequences: tracker_node parameters (ros2 run ... -p NAME:=VALUE)')
    args = parser.parse_args()
    env = isolated_ros_environment()
    os.makedirs(args.output, exist_ok=True)
    if args.sequences:
        return run_sequences(args, env)
    report = {}
    for name, speed in RUNS.items():
        print(f'[closed loop] {name} target (speed x{speed}), {args.seconds:.0f} s ...', flush=True)
        sim = {'seed': args.seed, 'target_speed': speed, 'start_offset_deg': 8.0}
        recording = run_oracle_loop(args.seconds, sim, {'image_width': 640, 'image_height': 360}, env,
                                    os.path.join(args.output, f'logs_{name}'))
        report[name] = centring_metrics(recording)
        plot = os.path.join(args.output, f'centring_{name}.png')
        plot_closed_loop(recording, plot, f'{name} target (x{speed}): centring error and commands')
        print(f'  plot: {plot}')
    print(f'\n{"target":>6} {"frames":>6} {"settling s":>10} {"RMS after %":>11} {"max after %":>11} '
          f'{"RMS all %":>9}')
    for name, m in report.items():
        print(f'{name:>6} {m["frames"]:6d} {m["settling_s"]:10.2f} {100 * m["rms_after_settling"]:11.2f} '
              f'{100 * m["max_after_settling"]:11.2f} {100 * m["rms_overall"]:9.2f}')
    with open(os.path.join(args.output, 'metrics.json'), 'w') as handle:
        json.dump(report, handle, indent=2)
    return 0


def run_sequences(args, env: Dict[str, str]) -> int:
    """Both detection sources on every sequence large enough; table, plots, metrics.json."""
    if not os.path.isdir(args.sequences):
        print(f'ptz_closed_loop: {args.sequences} is absent (the shared sequences live in ../shared)',
              file=sys.stderr)
        return 2
    worlds = windowed_worlds(args.sequences, args.only or [], CAMERA)
    if any('=' not in item for item in args.tracker_parameters):
        print('ptz_closed_loop: --tracker-parameters takes NAME=VALUE items', file=sys.stderr)
        return 2
    tracker = dict(item.split('=', 1) for item in args.tracker_parameters)
    report: Dict[str, Dict[str, dict]] = {}
    for name, world in worlds.items():
        frames = recorded_frames(len(world), args.seconds, args.fps)
        runs = {}
        for detector in args.detectors:
            print(f'[closed loop] {name}, {detector} as the detection, {frames} frames ...', flush=True)
            sim = sim_parameters(str(pathlib.Path(args.sequences) / name), args.fps, CAMERA.width,
                                 CAMERA.height)
            logs = os.path.join(args.output, f'logs_{name}_{detector}')
            runs[detector] = run_sequence_loop(sim, frames, env, logs, detector, tracker=tracker)
        report[name] = {d: sequence_metrics(r, world.geometry) for d, r in runs.items()}
        plot = os.path.join(args.output, f'sequence_{name}.png')
        title = f'{name}: digital PTZ over the recording, {frames} frames, {args.fps:g} fps'
        plot_sequence_runs(runs, plot, title)
        print(f'  plot: {plot}')
    print_sequence_table(report)
    with open(os.path.join(args.output, 'sequence_metrics.json'), 'w') as handle:
        json.dump(report, handle, indent=2)
    return 0


def print_sequence_table(report: Dict[str, Dict[str, dict]]) -> None:
    """Print the results as the README's Markdown table."""
    print('\n| sequence | detection | frames | target inside | RMS centring | p95 centring '
          '| zoom mean (min–max) | target size | window at an edge |')
    print('|---|---|---|---|---|---|---|---|---|')
    for name, runs in report.items():
        for detector, m in runs.items():
            label = 'ground truth' if detector == 'oracle' else 'tracker_node'
            zoom = f'{m["zoom_mean"]:.2f} ({m["zoom_min"]:.2f}–{m["zoom_max"]:.2f})'
            print(f'| {name} | {label} | {m["frames"]} | {100 * m["inside"]:.0f} % '
                  f'| {100 * m["rms_centring"]:.1f} % | {100 * m["p95_centring"]:.1f} % | {zoom} '
                  f'| {m["size_fraction"]:.2f} | {100 * m["at_edge"]:.0f} % |')


if __name__ == '__main__':
    sys.exit(main())
