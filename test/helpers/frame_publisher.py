"""A camera stand-in in its own process: publishes a sequence's frames as bgr8 on a topic, stamped now.

    frame_publisher.py SEQUENCE_DIR TOPIC GO_FILE [--rate 10] [--frames 40]

Publishes the first frame over and over (so a target can be set on it) until GO_FILE exists, then the
next frames at `--rate`, then holds the last one; until SIGINT/SIGTERM.
"""
import argparse
import os
import pathlib
import signal
import sys
import time

import cv2
import numpy as np
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2]))
from siamtpn_core.sequences import list_frames  # noqa: E402


def to_message(path: pathlib.Path) -> Image:
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    height, width = bgr.shape[:2]
    return Image(height=height, width=width, encoding='bgr8', step=width * 3,
                 data=np.ascontiguousarray(bgr).tobytes())


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument('sequence')
    parser.add_argument('topic')
    parser.add_argument('go_file')
    parser.add_argument('--rate', type=float, default=10.0)
    parser.add_argument('--frames', type=int, default=40)
    args = parser.parse_args()
    messages = [to_message(p) for p in list_frames(pathlib.Path(args.sequence))[:args.frames]]
    stop = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.append(True))
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = rclpy.create_node('frame_publisher')
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
    publisher = node.create_publisher(Image, args.topic, qos)
    index = 0
    while not stop:
        if index > 0 or os.path.exists(args.go_file):
            index = min(index + 1, len(messages) - 1)
        msg = messages[index]
        msg.header.stamp = node.get_clock().now().to_msg()
        msg.header.frame_id = 'camera'
        publisher.publish(msg)
        time.sleep(1.0 / args.rate)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
