"""Today's main job: tracker_node live over DDS on a generated sequence, target set by parameter service.

No trained SiamTPN weights ship yet, so the network is randomly initialised (seeded): the run shows the
whole pipeline (DDS transport, target setting, per-frame timing), not tracking quality. Pass --weights
with a real checkpoint to track for real.
"""
import argparse
import os
import pathlib
import signal
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection2D

from siamtpn_core.checkpoint import save_random_checkpoint

ROOT = pathlib.Path(__file__).resolve().parent.parent


def say(text: str) -> None:
    print(f'[demo] {text}', flush=True)


def make_frames(count: int, height: int = 360, width: int = 640):
    rng = np.random.default_rng(1)
    background = np.kron(rng.integers(0, 256, (height // 8, width // 8, 3), dtype=np.uint8),
                         np.ones((8, 8, 1), np.uint8))
    target = np.kron(rng.integers(0, 256, (8, 8, 3), dtype=np.uint8), np.ones((6, 6, 1), np.uint8))
    for index in range(count):
        x = int(200 + 120 * np.sin(index / 15))
        y = int(150 + 60 * np.cos(index / 20))
        frame = background.copy()
        frame[y:y + 48, x:x + 48] = target
        yield frame, (x, y, 48, 48)


def random_checkpoint(folder: str) -> str:
    path = os.path.join(folder, 'random_siamtpn.pt')
    save_random_checkpoint(path, seed=0)
    return path


def main() -> int:
    """Run the demo and print its summary."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--weights', help='a real checkpoint (default: seeded random weights)')
    parser.add_argument('--frames', type=int, default=150)
    parser.add_argument('--rate', type=float, default=10.0, help='frames per second published')
    args = parser.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               ROS_DOMAIN_ID=os.environ.get('ROS_DOMAIN_ID', str(100 + os.getpid() % 30)),
               FASTRTPS_DEFAULT_PROFILES_FILE=str(ROOT / 'config' / 'fastdds_profile.xml'))
    os.environ.update({k: env[k] for k in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_DOMAIN_ID',
                                           'FASTRTPS_DEFAULT_PROFILES_FILE')})
    with tempfile.TemporaryDirectory() as tmp:
        weights = args.weights or random_checkpoint(tmp)
        say(f'starting tracker_node (weights: {"random, seeded" if not args.weights else weights})')
        exe = pathlib.Path(sys.prefix) / 'lib' / 'siamtpn_ros' / 'tracker_node'
        node_proc = subprocess.Popen([str(exe), '--ros-args', '-p', f'weights:={weights}',
                                      '-p', 'max_frame_age_ms:=0.0', '-r', 'image:=/camera/image_raw'],
                                     env=env)
        try:
            return run_client(args, node_proc)
        finally:
            node_proc.send_signal(signal.SIGINT)
            node_proc.wait(timeout=20)


def run_client(args, node_proc) -> int:
    rclpy.init()
    node = rclpy.create_node('demo_client')
    reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    detections, timings = [], []
    node.create_subscription(Detection2D, '/tracker_node/detection', detections.append, reliable)
    node.create_subscription(DiagnosticArray, '/tracker_node/timing', timings.append, reliable)
    publisher = node.create_publisher(Image, '/camera/image_raw', reliable)
    client = node.create_client(SetParameters, '/tracker_node/set_parameters')
    say('waiting for tracker_node ...')
    while not client.service_is_ready() and node_proc.poll() is None:
        rclpy.spin_once(node, timeout_sec=0.2)
    if node_proc.poll() is not None:
        say('tracker_node exited')
        return 1
    frames = list(make_frames(args.frames))
    period = 1.0 / args.rate
    truth = []
    for index, (frame, box) in enumerate(frames):
        msg = Image(height=frame.shape[0], width=frame.shape[1], encoding='rgb8', step=frame.shape[1] * 3,
                    data=frame.tobytes())
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.header.frame_id = 'camera'
        publisher.publish(msg)
        truth.append(box)
        if index == 3:
            say(f'operator sets the target through the parameter service: target_box {list(box)}')
            value = Parameter('target_box', value=[float(v) for v in box]).get_parameter_value()
            future = client.call_async(SetParameters.Request(
                parameters=[ParameterMsg(name='target_box', value=value)]))
            rclpy.spin_until_future_complete(node, future, timeout_sec=10)
            result = future.result().results[0]
            say(f'target taken: {result.successful} {result.reason}')
        end = time.monotonic() + period
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=max(0.0, end - time.monotonic()))
    end = time.monotonic() + 2
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    summarize(frames, detections, timings)
    node.destroy_node()
    rclpy.shutdown()
    return 0


def summarize(frames, detections, timings) -> None:
    values = [{kv.key: kv.value for kv in t.status[0].values} for t in timings]
    tracked = [v for v in values if v['state'] != 'IDLE']
    total = [float(v['total_ms']) for v in tracked]
    latency = [float(v['latency_ms']) for v in tracked]
    say('summary')
    print(f'  frames published      {len(frames)}')
    print(f'  frames processed      {len(values)} ({len(tracked)} while tracking)')
    print(f'  detections            {len(detections)}')
    if total:
        q = statistics.quantiles(latency, n=20) if len(latency) > 1 else latency * 19
        print(f'  tracker step          {statistics.median(total):.1f} ms median '
              f'({1000 / statistics.median(total):.1f} FPS)')
        print(f'  latency p50 / p95     {statistics.median(latency):.1f} / {q[18]:.1f} ms')
        print(f'  dropped frames        {values[-1]["dropped_frames"]}')


if __name__ == '__main__':
    sys.exit(main())
