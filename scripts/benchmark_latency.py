"""tracker_node end-to-end latency against the bare tracker, at several input rates.

Publishes 1280x720 bgr8 frames (uav_boat1 from ../shared when present, else procedural frames) at each
rate to a running tracker_node (threads=1), and measures the time from publishing a frame to receiving
its detection. Right before each rate it times `Tracker.track()` alone on the same frames (this VM's
speed drifts by tens of percent within minutes, so each rate is compared with a bare run of its own);
the ratio of the two p50s is the node's overhead. Prints a table; nothing here is a pass/fail test.

    .venv/bin/python scripts/benchmark_latency.py [--rates 10 30 60] [--seconds 20] [--weights CKPT]
"""
import argparse
import os
import pathlib
import statistics
import struct
import sys
import tempfile
import time
from typing import Dict, List

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection2D

from siamtpn_core import Tracker
from siamtpn_core.checkpoint import save_random_checkpoint
from siamtpn_core.sequences import list_frames, read_groundtruth, read_rgb
from siamtpn_core.synthetic import ProceduralSequence
from siamtpn_ros.bags.bag_io import stamp_ns
from siamtpn_ros.common.client_node import ClientNode
from siamtpn_ros.common.launching import isolated_ros_environment, start_node, stop_node

SHARED_SEQUENCE = pathlib.Path(__file__).resolve().parents[2] / 'shared' / 'data' / 'sequences' / 'uav_boat1'


def load_frames(count: int):
    """RGB frames and the first box: the real 1280x720 sequence if available, else procedural."""
    if SHARED_SEQUENCE.is_dir():
        paths = list_frames(str(SHARED_SEQUENCE / 'img'))[:count]
        boxes = read_groundtruth(str(SHARED_SEQUENCE / 'groundtruth.txt'))
        return [read_rgb(p) for p in paths], tuple(boxes[0]), 'uav_boat1 (1280x720)'
    sequence = ProceduralSequence(seed=11, length=count, size=(720, 1280))
    frames = [sequence.frame(i) for i in range(count)]
    return [f.image for f in frames], tuple(frames[0].box_xywh), 'procedural (1280x720)'


def percentile(values: List[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float('nan')


def bare_track_times(tracker: Tracker, frames, box) -> List[float]:
    """Milliseconds per `track()` over the frames, from a fresh init."""
    tracker.init(frames[0], box)
    times = []
    for frame in frames[1:]:
        start = time.perf_counter()
        tracker.track(frame)
        times.append((time.perf_counter() - start) * 1e3)
    return times


class Driver(ClientNode):
    """Publishes frames at a rate and records when each frame's detection arrives."""

    def __init__(self) -> None:
        super().__init__('latency_benchmark')
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.sent: Dict[int, float] = {}
        self.latency: List[float] = []
        self.timings: List[dict] = []
        self.node.create_subscription(Detection2D, '/tracker_node/detection', self._on_detection, reliable)
        self.node.create_subscription(DiagnosticArray, '/tracker_node/timing', self._on_timing, reliable)
        self.publisher = self.node.create_publisher(Image, '/bench/image', reliable)

    def _on_detection(self, msg: Detection2D) -> None:
        key = stamp_ns(msg)
        if key in self.sent:
            self.latency.append((time.perf_counter() - self.sent.pop(key)) * 1e3)

    def _on_timing(self, msg: DiagnosticArray) -> None:
        self.timings.append({kv.key: kv.value for kv in msg.status[0].values})

    def publish(self, serialized: bytes, height: int, width: int) -> None:
        """Publish a pre-serialised frame with a fresh stamp patched in, as cheaply as a camera driver.

        (Building and serialising a 1280x720 Image in Python costs ~50 ms, which would load the
        machine more than the node under test.) CDR: 4-byte encapsulation, then stamp sec, nanosec.
        """
        now = self.node.get_clock().now().nanoseconds
        sec, nanosec = divmod(now, 1_000_000_000)
        frame = bytearray(serialized)
        frame[4:12] = struct.pack('<iI', sec, nanosec)
        self.sent[now] = time.perf_counter()
        self.publisher.publish(bytes(frame))

    def set_target(self, box) -> str:
        result = self.set_parameters('tracker_node', {'target_box': [float(v) for v in box]})
        if result is None:
            return 'tracker_node/set_parameters did not answer'
        return '' if result.successful else result.reason

    def run_rate(self, encoded, height: int, width: int, box, rate: float, seconds: float) -> dict:
        self.timings = []
        while not self.timings:  # until the node has a frame (it answers every frame with timing)
            self.publish(encoded[0], height, width)
            self.spin_for(0.5)
        refused = self.set_target(box)
        if refused:
            raise RuntimeError(f'target refused: {refused}')
        self.spin_for(0.5)
        self.sent.clear()
        self.latency, self.timings = [], []
        period, count = 1.0 / rate, int(seconds * rate)
        start = time.monotonic()
        for index in range(count):
            self.publish(encoded[1 + index % (len(encoded) - 1)], height, width)
            self.spin_for(max(0.0, start + (index + 1) * period - time.monotonic()))
        self.spin_for(1.0)
        tracked = [t for t in self.timings if t['state'] != 'IDLE']
        dropped = int(tracked[-1]['dropped_frames']) - int(tracked[0]['dropped_frames']) if tracked else 0
        return {'rate': rate, 'published': count, 'processed': len(tracked), 'dropped': dropped,
                'latency': list(self.latency), 'step': [float(t['total_ms']) for t in tracked],
                'pre': [float(t['preprocess_ms']) for t in tracked],
                'inference': [float(t['inference_ms']) for t in tracked],
                'node_latency': [float(t['latency_ms']) for t in tracked],
                'transport': [float(t['transport_ms']) for t in tracked]}


def main() -> int:
    """Run the benchmark and print its table."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--rates', type=float, nargs='+', default=[10.0, 30.0, 60.0])
    parser.add_argument('--seconds', type=float, default=20.0, help='stream length per rate')
    parser.add_argument('--weights', help='checkpoint (default: seeded random weights of the official size)')
    parser.add_argument('--frames', type=int, default=60, help='distinct frames cycled through')
    parser.add_argument('--backend', default='torch',
                        choices=['torch', 'onnxruntime', 'openvino', 'amx', 'avx2'])
    parser.add_argument('--precision', default='fp32', choices=['fp32', 'bf16'])
    args = parser.parse_args()
    env = isolated_ros_environment()
    frames, box, source = load_frames(args.frames)
    height, width = frames[0].shape[:2]
    encoded = [serialize_message(Image(height=height, width=width, encoding='bgr8', step=width * 3,
                                       data=np.ascontiguousarray(f[..., ::-1]).tobytes())) for f in frames]
    with tempfile.TemporaryDirectory() as tmp:
        weights = args.weights or os.path.join(tmp, 'random.pt')
        if not args.weights:
            save_random_checkpoint(weights, seed=0)
        print(f'frames: {source}; weights: {args.weights or "seeded random (official size)"}; '
              f'backend {args.backend} {args.precision}', flush=True)
        bare_tracker = Tracker.from_checkpoint(weights, backend=args.backend, precision=args.precision,
                                               threads=1, score_threshold=0.0)
        node = start_node('tracker_node', {'weights': weights, 'threads': 1, 'score_threshold': 0.0,
                                           'backend': args.backend, 'precision': args.precision,
                                           'image_reliability': 'reliable', 'max_frame_age_ms': 0.0},
                          remaps=['image:=/bench/image'], env=env, log_path=os.path.join(tmp, 'node.log'))
        driver = Driver()
        try:
            results = []
            for rate in args.rates:
                bare = bare_track_times(bare_tracker, frames, box)
                results.append({**driver.run_rate(encoded, height, width, box, rate, args.seconds),
                                'bare': bare})
        finally:
            driver.close()
            stop_node(node)
    print_table(results)
    return 0


def print_table(results: List[dict]) -> None:
    """One row per rate; overheads against the bare run made just before that rate."""
    print(f'\n{"rate Hz":>8} {"bare p50":>8} {"published":>9} {"processed":>9} {"dropped":>7} '
          f'{"node step p50":>13} '
          f'{"latency p50":>11} {"latency p95":>11} {"overhead p50":>12} {"step/bare":>9} '
          f'{"convert p50":>11} {"network p50":>11} {"transport p50":>13} {"wait p50":>9}')
    for r in results:
        bare_p50 = statistics.median(r['bare'])
        p50 = percentile(r['latency'], 50)
        # frame callback -> start of processing: dispatch and waiting for the frame before it
        wait = [lat - step - transport for lat, step, transport
                in zip(r['node_latency'], r['step'], r['transport'])]
        print(f'{r["rate"]:8.0f} {bare_p50:5.1f} ms {r["published"]:9d} {r["processed"]:9d} '
              f'{r["dropped"]:7d} '
              f'{percentile(r["step"], 50):11.1f} ms {p50:8.1f} ms {percentile(r["latency"], 95):8.1f} ms '
              f'{100 * (p50 / bare_p50 - 1):+11.1f}% '
              f'{100 * (percentile(r["step"], 50) / bare_p50 - 1):+8.1f}% '
              f'{percentile(r["pre"], 50):8.1f} ms {percentile(r["inference"], 50):8.1f} ms '
              f'{percentile(r["transport"], 50):10.1f} ms {percentile(wait, 50):6.1f} ms')


if __name__ == '__main__':
    sys.exit(main())
