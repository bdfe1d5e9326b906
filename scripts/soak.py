"""Endurance of tracker_node: a stream for a given time, RSS, latency and frame counts every 10 s.

Publishes a real sequence (uav_boat1 from ../shared, resized; procedural frames without it) at a fixed
rate to a running tracker_node (fast backend by default, one thread), sets the target again at the start
of every lap of the sequence, and every `--sample-s` seconds records the node's RSS, the publish-to-
detection latency of that window, frames published / processed, the drops the node reports and the
frames that vanished without being reported (lost inside DDS). Ends the node with SIGTERM and times its
exit. Prints a table per size and writes a plot; a benchmark, not a test.

    .venv/bin/python scripts/soak.py --minutes 60 --sizes 640x360 [1280x720] [--rate 30] [--backend auto]
"""
import argparse
import os
import pathlib
import signal
import statistics
import sys
import tempfile
import time
from typing import Dict, List

import cv2
import numpy as np
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image

from benchmark_latency import Driver
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.sequences import list_frames, read_groundtruth, read_rgb
from siamtpn_core.synthetic import ProceduralSequence
from siamtpn_ros.common.launching import isolated_ros_environment, start_node

SHARED_SEQUENCE = pathlib.Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'sequences' / 'uav_boat1'


def load_sequence(width: int, height: int, count: int):
    """Frames (RGB, resized to width x height) and their boxes in the resized frames."""
    if SHARED_SEQUENCE.is_dir():
        paths = list_frames(str(SHARED_SEQUENCE / 'img'))[:count]
        boxes = read_groundtruth(str(SHARED_SEQUENCE / 'groundtruth.txt'))[:len(paths)]
        frames = [read_rgb(p) for p in paths]
    else:
        sequence = ProceduralSequence(seed=11, length=count, size=(720, 1280))
        frames = [sequence.frame(i).image for i in range(count)]
        boxes = [sequence.frame(i).box_xywh for i in range(count)]
    sx, sy = width / frames[0].shape[1], height / frames[0].shape[0]
    resized = [cv2.resize(f, (width, height), interpolation=cv2.INTER_AREA) for f in frames]
    return resized, [(x * sx, y * sy, w * sx, h * sy) for x, y, w, h in boxes]


def rss_mib(pid: int) -> float:
    """Resident memory of a process in MiB."""
    with open(f'/proc/{pid}/status') as handle:
        return next(int(line.split()[1]) for line in handle if line.startswith('VmRSS:')) / 1024


def soak(size: str, args, env: Dict[str, str], log_dir: str) -> dict:
    """One soak run at one frame size; returns its samples and the exit of the node."""
    width, height = (int(v) for v in size.split('x'))
    frames, boxes = load_sequence(width, height, args.frames)
    encoded = [serialize_message(Image(height=height, width=width, encoding='bgr8', step=width * 3,
                                       data=np.ascontiguousarray(f[..., ::-1]).tobytes())) for f in frames]
    parameters = {'weights': args.weights, 'threads': 1, 'backend': args.backend, 'score_threshold': 0.0,
                  'max_frame_age_ms': 500.0}
    node = start_node('tracker_node', parameters, remaps=['image:=/bench/image'], env=env,
                      log_path=os.path.join(log_dir, f'node_{size}.log'))
    driver = Driver()
    samples: List[dict] = []
    try:
        while not driver.timings:  # the node answers every frame with timing once it is up
            driver.publish(encoded[0], height, width)
            driver.spin_for(0.5)
        period = 1.0 / args.rate
        started = time.monotonic()
        next_sample, published, index = started + args.sample_s, 0, 0
        driver.timings, driver.latency = [], []
        while time.monotonic() - started < args.minutes * 60:
            lap_start = index % len(frames) == 0
            driver.publish(encoded[index % len(frames)], height, width)
            published += 1
            if lap_start:
                driver.spin_for(0.05)
                reason = driver.set_target(boxes[0])
                if reason:
                    print(f'target refused: {reason}', file=sys.stderr)
            index += 1
            driver.spin_for(max(0.0, started + index * period - time.monotonic()))
            if time.monotonic() >= next_sample:
                samples.append(_sample(driver, node.pid, published, started))
                next_sample += args.sample_s
                _print_sample(size, samples[-1])
    finally:
        driver.close()
        exit_s, code = _terminate(node)
    return {'size': size, 'samples': samples, 'exit_s': exit_s, 'exit_code': code}


def _sample(driver: Driver, pid: int, published: int, started: float) -> dict:
    tracked = [t for t in driver.timings if t['state'] != 'IDLE']
    sample = {'t_s': time.monotonic() - started, 'rss_mib': rss_mib(pid), 'published': published,
              'processed': len(driver.timings), 'latency_p50': statistics.median(driver.latency)
              if driver.latency else float('nan'),
              'node_dropped': int(driver.timings[-1]['dropped_frames']) if driver.timings else 0,
              'refused': int(driver.timings[-1].get('refused_frames', 0)) if driver.timings else 0,
              'received': int(driver.timings[-1].get('received_frames', 0)) if driver.timings else 0,
              'node_lost': int(driver.timings[-1].get('lost_frames', 0)) if driver.timings else 0,
              'tracking': len(tracked)}
    driver.latency = []
    return sample


def _print_sample(size: str, s: dict) -> None:
    print(f'{size} t={s["t_s"]:6.0f} s  RSS {s["rss_mib"]:6.1f} MiB  latency p50 {s["latency_p50"]:6.1f} ms  '
          f'published {s["published"]}  processed {s["processed"]}  node dropped {s["node_dropped"]}',
          flush=True)


def _terminate(node) -> tuple:
    sent = time.monotonic()
    node.send_signal(signal.SIGTERM)
    try:
        code = node.wait(timeout=10)
    except Exception:
        node.kill()
        return float('inf'), node.wait()
    return time.monotonic() - sent, code


def summarise(run: dict, warm_up_s: float) -> dict:
    """Growth after warm-up, latency drift, and frames that vanished without the node reporting them.

    The last sample is taken while frames are still in flight: one or two of them count as lost.
    The node's own counters (dropped, refused, received) come with its last timing message.
    """
    samples = run['samples']
    warm = [s for s in samples if s['t_s'] >= warm_up_s] or samples
    first, last = warm[0], samples[-1]
    minute = max(1, int(60 // max(1.0, samples[1]['t_s'] - samples[0]['t_s']))) if len(samples) > 1 else 1
    p50_first = statistics.median([s['latency_p50'] for s in warm[:minute]])
    p50_last = statistics.median([s['latency_p50'] for s in samples[-minute:]])
    # Frames neither processed nor reported by the node, as dropped (stale, or replaced by a newer one
    # before inference) or as lost in transport (gaps in the publisher's sequence numbers).
    unreported = last['published'] - last['processed'] - last['node_dropped'] - last['node_lost']
    # Of those, lost on the way to the node (the node never saw them) and timing messages lost on the
    # way back (the node processed the frame, the driver did not hear of it).
    before_node = last['published'] - last['received']
    timings_missing = last['received'] - last['node_dropped'] - last['refused'] - last['processed']
    return {'size': run['size'], 'minutes': last['t_s'] / 60, 'rss_after_warm_up': first['rss_mib'],
            'rss_end': last['rss_mib'], 'rss_growth_pct': 100 * (last['rss_mib'] / first['rss_mib'] - 1),
            'latency_p50_first_min': p50_first, 'latency_p50_last_min': p50_last,
            'latency_drift_pct': 100 * (p50_last / p50_first - 1), 'published': last['published'],
            'processed': last['processed'], 'node_dropped': last['node_dropped'],
            'node_lost': last['node_lost'],
            'lost_unreported': unreported, 'lost_before_node': before_node,
            'timings_missing': timings_missing, 'exit_s': run['exit_s'], 'exit_code': run['exit_code']}


def plot(runs: List[dict], path: str) -> None:
    """RSS, latency p50 and frame counts over time, one line per frame size."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    figure, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for run in runs:
        t = [s['t_s'] / 60 for s in run['samples']]
        axes[0].plot(t, [s['rss_mib'] for s in run['samples']], label=run['size'])
        axes[1].plot(t, [s['latency_p50'] for s in run['samples']], label=run['size'])
        missed = [s['published'] - s['processed'] for s in run['samples']]
        axes[2].plot(t, missed, label=f'{run["size"]} not processed')
        dropped = [s['node_dropped'] for s in run['samples']]
        axes[2].plot(t, dropped, '--', label=f'{run["size"]} node dropped')
    for axis, label in zip(axes, ('RSS (MiB)', 'latency p50 (ms)', 'frames')):
        axis.set_ylabel(label)
        axis.grid(True, alpha=0.3)
        axis.legend()
    axes[2].set_xlabel('minutes')
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def main() -> int:
    """Run the soak for each size; print the table, write the plot."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--minutes', type=float, default=60.0, help='per size')
    parser.add_argument('--sizes', nargs='+', default=['640x360'])
    parser.add_argument('--rate', type=float, default=30.0)
    parser.add_argument('--backend', default='auto')
    parser.add_argument('--weights', default=str(DEFAULT_MODEL))
    parser.add_argument('--frames', type=int, default=90, help='frames of the sequence in one lap')
    parser.add_argument('--sample-s', type=float, default=10.0)
    parser.add_argument('--warm-up-s', type=float, default=60.0)
    parser.add_argument('--output', default='output/soak')
    args = parser.parse_args()
    os.makedirs(args.output, exist_ok=True)
    env = isolated_ros_environment()
    with tempfile.TemporaryDirectory() as log_dir:
        runs = [soak(size, args, env, log_dir) for size in args.sizes]
    rows = [summarise(run, args.warm_up_s) for run in runs]
    keys = list(rows[0])
    print('\n| ' + ' | '.join(keys) + ' |\n|' + '---|' * len(keys))
    for row in rows:
        print('| ' + ' | '.join(f'{v:.2f}' if isinstance(v, float) else str(v) for v in row.values()) + ' |')
    plot(runs, os.path.join(args.output, 'soak.png'))
    print(f'plot: {os.path.join(args.output, "soak.png")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
