"""PTZ closed loop with a ground-truth oracle: settling time and centring error for a slow and a fast target.

Runs ptz_sim_node + ptz_controller_node (config/ptz.yaml defaults) over DDS with the simulator's true
box fed back as the detection, so the control loop is judged apart from the network. Writes one PNG of
centring error and commands per run, and prints a table.

    .venv/bin/python scripts/ptz_closed_loop.py [--seconds 30] [--output output/ptz_closed_loop]
"""
import argparse
import json
import os
import sys

from siamtpn_ros.ptz.closed_loop import centring_metrics, plot_closed_loop, run_oracle_loop
from siamtpn_ros.common.launching import isolated_ros_environment

RUNS = {'slow': 1.0, 'fast': 2.5}


def main() -> int:
    """Run both targets and report."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--seconds', type=float, default=30.0, help='length of each run')
    parser.add_argument('--output', default='output/ptz_closed_loop')
    parser.add_argument('--seed', type=int, default=3)
    args = parser.parse_args()
    env = isolated_ros_environment()
    os.makedirs(args.output, exist_ok=True)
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


if __name__ == '__main__':
    sys.exit(main())
