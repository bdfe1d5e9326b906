"""bag_replay: play a bag's camera stream into a running tracker_node and record what it answers.

    ros2 run siamtpn_ros bag_replay INPUT_BAG OUTPUT_BAG [--mode lockstep|realtime] [--rate 1.0]
                                    [--init groundtruth|recorded|none] [--storage sqlite3|mcap]

realtime: frames go out with their recorded spacing (scaled by --rate), as a live camera would send
them; what the node drops shows. lockstep: the next frame goes out only once the node has answered the
previous one on ~/timing (or --timeout passed): deterministic validation. Frames are re-stamped with
the current time (so the node's age checks and latency figures mean what they do live); the output bag
holds the node's ~/detection and ~/timing, the ground truth re-stamped to match, and the target that was
set (on <node>/init). Run the node with `-r image:=/camera/image_raw` (the recorded topic).
"""
import argparse
import sys
import time
from typing import Dict, List, Optional, Sequence

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState
from tqdm import tqdm
from vision_msgs.msg import Detection2D

from .bag_io import (BagError, BagWriter, CAMERA_INFO, COMPRESSED, DETECTION, detection_box, DIAGNOSTICS,
                     IMAGE, read_messages, stamp_ns, STORAGES, topics)
from ..common.client_node import ClientNode, stop_on_ctrl_c

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
ROS_TYPES = {IMAGE: Image, COMPRESSED: CompressedImage, CAMERA_INFO: CameraInfo, DETECTION: Detection2D}


class Frame:
    """One recorded camera frame with what was logged alongside it."""

    def __init__(self, time_ns: int, msgtype: str, raw: bytes, stamp_ns: int) -> None:
        self.time_ns, self.msgtype, self.raw, self.stamp_ns = time_ns, msgtype, raw, stamp_ns
        self.info: Optional[bytes] = None
        self.truth: Optional[object] = None
        self.truth_raw: Optional[bytes] = None
        self.inits: List[bytes] = []


def load_frames(path: str, image_topic: str, node: str) -> List[Frame]:
    """Read the bag's frames in order, each with its camera_info, ground truth and target settings."""
    available = topics(path)
    if image_topic not in available:
        compressed = image_topic + '/compressed'
        if compressed not in available:
            raise BagError(f'{path}: no image topic {image_topic} (or {compressed}); topics: '
                           f'{", ".join(sorted(available)) or "none"}')
        image_topic = compressed
    info_topic = image_topic.rsplit('/', 1)[0] + '/camera_info'
    if image_topic.endswith('/compressed'):
        info_topic = image_topic.rsplit('/', 2)[0] + '/camera_info'
    frames: List[Frame] = []
    by_stamp: Dict[int, Frame] = {}
    pending: Dict[str, Dict[int, object]] = {'info': {}, 'truth': {}}
    init_topic = f'/{node}/init'
    wanted = [image_topic, info_topic, '/groundtruth', init_topic]
    for topic, time_ns, msg, raw in read_messages(path, wanted, required=[image_topic]):
        if topic == image_topic:
            frame = Frame(time_ns, available[image_topic][0], raw, stamp_ns(msg))
            frames.append(frame)
            by_stamp[frame.stamp_ns] = frame
            frame.info = pending['info'].pop(frame.stamp_ns, None)
            if frame.stamp_ns in pending['truth']:
                frame.truth, frame.truth_raw = pending['truth'].pop(frame.stamp_ns)
        elif topic == init_topic and frames:
            frames[-1].inits.append(raw)
        else:
            key, value = ('info', raw) if topic == info_topic else ('truth', (msg, raw))
            target = by_stamp.get(stamp_ns(msg))
            if target is None:
                pending[key][stamp_ns(msg)] = value
            elif key == 'info':
                target.info = value
            else:
                target.truth, target.truth_raw = value
    return frames


class Replayer(ClientNode):
    """Publishes frames, sets the target, and writes the node's answers to the output bag."""

    def __init__(self, node_name: str, image_topic: str, writer: BagWriter, record_images: bool = False,
                 record_commands: str = '') -> None:
        super().__init__('bag_replay')
        self.node_name = node_name.strip('/')
        self.writer = writer
        self.image_topic = image_topic
        self.record_images = record_images
        self.answered: set = set()
        info_topic = image_topic.rsplit('/', 1)[0] + '/camera_info'
        self.publishers = {
            IMAGE: self.node.create_publisher(Image, image_topic, RELIABLE),
            COMPRESSED: self.node.create_publisher(CompressedImage, image_topic + '/compressed', RELIABLE),
            CAMERA_INFO: self.node.create_publisher(CameraInfo, info_topic, RELIABLE)}
        self.init_pub = self.node.create_publisher(Detection2D, f'/{self.node_name}/init', RELIABLE)
        self.node.create_subscription(Detection2D, f'/{self.node_name}/detection', self._on_detection,
                                      RELIABLE, raw=True)
        self.node.create_subscription(DiagnosticArray, f'/{self.node_name}/timing', self._on_timing,
                                      RELIABLE, raw=True)
        if record_commands:
            def on_command(raw: bytes) -> None:
                writer.write_raw(record_commands, 'sensor_msgs/msg/JointState', raw, time.time_ns())
            self.node.create_subscription(JointState, record_commands, on_command, RELIABLE, raw=True)

    def _on_detection(self, raw: bytes) -> None:
        self.writer.write_raw(f'/{self.node_name}/detection', DETECTION, raw, time.time_ns())

    def _on_timing(self, raw: bytes) -> None:
        self.writer.write_raw(f'/{self.node_name}/timing', DIAGNOSTICS, raw, time.time_ns())
        self.answered.add(stamp_ns(deserialize_message(raw, DiagnosticArray)))

    def wait_for_node(self, timeout: float = 30.0) -> bool:
        """Until the node subscribes to the image topic."""
        image = self.publishers[IMAGE]
        return self.spin_until(lambda: image.get_subscription_count() > 0
                               or self.publishers[COMPRESSED].get_subscription_count() > 0, timeout)

    def publish(self, frame: Frame, record: bool = True) -> int:
        """Publish a frame (and its camera_info) with a fresh stamp; returns the new stamp (ns).

        With `record`, the images (if asked for) and the ground truth go to the output bag under it.
        """
        now = self.node.get_clock().now()
        msg = deserialize_message(frame.raw, ROS_TYPES[frame.msgtype])
        msg.header.stamp = now.to_msg()
        if frame.info is not None:
            info = deserialize_message(frame.info, CameraInfo)
            info.header.stamp = msg.header.stamp
            self.publishers[CAMERA_INFO].publish(info)
        self.publishers[frame.msgtype].publish(msg)
        new_stamp = now.nanoseconds
        if record:
            self.record(frame, msg, new_stamp)
        return new_stamp

    def record(self, frame: Frame, msg, stamp_ns: int) -> None:
        """Write the frame as sent (with --record-images) and its re-stamped ground truth."""
        if self.record_images:
            topic = self.image_topic + ('/compressed' if frame.msgtype == COMPRESSED else '')
            self.writer.write_raw(topic, frame.msgtype, serialize_message(msg), stamp_ns)
        if frame.truth_raw is not None:
            truth = deserialize_message(frame.truth_raw, Detection2D)
            truth.header.stamp = msg.header.stamp
            self.writer.write_raw('/groundtruth', DETECTION, serialize_message(truth), stamp_ns)

    def publish_until_answered(self, frame: Frame, timeout: float, attempts: int = 10) -> int:
        """Publish a frame until the node answers it; only the answered copy is recorded.

        A node that has just started may not have matched our publisher yet and miss the first copies.
        """
        for _ in range(attempts):
            stamp = self.publish(frame, record=False)
            if self.spin_until(lambda: stamp in self.answered, timeout / attempts):
                break
        msg = deserialize_message(frame.raw, ROS_TYPES[frame.msgtype])
        msg.header.stamp = rclpy.time.Time(nanoseconds=stamp).to_msg()
        self.record(frame, msg, stamp)
        return stamp

    def set_target(self, box, stamp: int) -> str:
        """Target through the node's parameter service (on its latest frame); '' or the refusal."""
        result = self.set_parameters(self.node_name, {'target_box': [float(v) for v in box]})
        if result is None:
            return f'/{self.node_name}/set_parameters did not answer (is {self.node_name} running?)'
        if not result.successful:
            return result.reason
        self._record_init(box, stamp)
        return ''

    def replay_init(self, raw: bytes, stamp: int) -> None:
        """Publish a recorded ~/init message, re-stamped onto the frame just sent."""
        msg = deserialize_message(raw, Detection2D)
        msg.header.stamp = rclpy.time.Time(nanoseconds=stamp).to_msg()
        self.init_pub.publish(msg)
        self.writer.write_raw(f'/{self.node_name}/init', DETECTION, serialize_message(msg), stamp)

    def _record_init(self, box, stamp: int) -> None:
        msg = Detection2D()
        msg.header.stamp = rclpy.time.Time(nanoseconds=stamp).to_msg()
        msg.bbox.center.position.x = float(box[0] + box[2] / 2)
        msg.bbox.center.position.y = float(box[1] + box[3] / 2)
        msg.bbox.size_x, msg.bbox.size_y = float(box[2]), float(box[3])
        self.writer.write_raw(f'/{self.node_name}/init', DETECTION, serialize_message(msg), stamp)


def truth_box(frame: Frame):
    """x, y, w, h of a frame's ground truth, or None."""
    return detection_box(frame.truth) if frame.truth is not None else None


def replay(args) -> Dict[str, int]:
    """Run the replay; returns counts of frames sent, answered and timed out."""
    frames = load_frames(args.input, args.image_topic, args.node)
    counts = {'frames': len(frames), 'answered': 0, 'timeouts': 0}
    with BagWriter(args.output, args.storage) as writer:
        replayer = Replayer(args.node, args.image_topic, writer, args.record_images, args.record_commands)
        try:
            if not replayer.wait_for_node(args.startup_timeout):
                raise BagError(f'no subscriber on {args.image_topic}: is {args.node} running and remapped?')
            _run(replayer, frames, args, counts)
            replayer.spin_for(1.0)  # late answers
        finally:
            replayer.close()
    return counts


def _run(replayer: Replayer, frames: List[Frame], args, counts: Dict[str, int]) -> None:
    initialised = args.init != 'groundtruth'
    start_wall, start_log = time.monotonic(), frames[0].time_ns if frames else 0
    for frame in tqdm(frames, desc=f'bag_replay ({args.mode})', unit='frame'):
        if args.mode == 'realtime':
            due = start_wall + (frame.time_ns - start_log) / 1e9 / args.rate
            replayer.spin_until(lambda: time.monotonic() >= due, max(0.0, due - time.monotonic()) + 1)
        first_box = args.init_box or truth_box(frame)
        setting_target = not initialised and first_box is not None
        # The target is set on the node's latest frame: make sure it holds this one.
        if setting_target:
            stamp = replayer.publish_until_answered(frame, args.timeout)
        else:
            stamp = replayer.publish(frame)
        if args.init == 'recorded':
            for raw in frame.inits:
                replayer.replay_init(raw, stamp)
        if setting_target:
            reason = replayer.set_target(first_box, stamp)
            if reason:
                raise BagError(f'target refused: {reason}')
            initialised = True
            continue
        if args.mode == 'lockstep':
            if replayer.spin_until(lambda: stamp in replayer.answered, args.timeout):
                counts['answered'] += 1
            else:
                counts['timeouts'] += 1
    if args.mode == 'realtime':
        counts['answered'] = len(replayer.answered)


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('input', help='bag to play')
    p.add_argument('output', help='bag to write the node\'s answers to (must not exist)')
    p.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    p.add_argument('--rate', type=float, default=1.0, help='realtime speed factor')
    p.add_argument('--init', choices=('groundtruth', 'recorded', 'none'), default='groundtruth',
                   help='set the target from the first ground-truth box, replay recorded <node>/init, or not')
    p.add_argument('--node', default='tracker_node', help='name of the tracker node')
    p.add_argument('--image-topic', default='/camera/image_raw')
    p.add_argument('--storage', choices=sorted(STORAGES), default='sqlite3')
    p.add_argument('--timeout', type=float, default=5.0, help='lockstep: seconds to wait for an answer')
    p.add_argument('--startup-timeout', type=float, default=30.0)
    p.add_argument('--init-box', type=float, nargs=4, metavar=('X', 'Y', 'W', 'H'),
                   help='with --init groundtruth: set this box on the first frame instead')
    p.add_argument('--record-images', action='store_true', help='also write the frames as sent')
    p.add_argument('--record-commands', default='', metavar='TOPIC',
                   help='also record this JointState topic (e.g. /ptz_controller_node/cmd)')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of `ros2 run siamtpn_ros bag_replay`."""
    argv = argv if argv is not None else rclpy.utilities.remove_ros_args(sys.argv)[1:]
    args = build_parser().parse_args(argv)
    if args.rate <= 0:
        print('bag_replay: --rate must be > 0', file=sys.stderr)
        return 2
    stop_on_ctrl_c()
    try:
        counts = replay(args)
    except BagError as exc:
        print(f'bag_replay: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('bag_replay: interrupted; the output bag holds what was recorded so far', file=sys.stderr)
        return 130
    print(f'replayed {counts["frames"]} frames: {counts["answered"]} answered, '
          f'{counts["timeouts"]} timed out -> {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
