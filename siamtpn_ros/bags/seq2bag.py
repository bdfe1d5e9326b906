"""seq2bag: a folder of frames with groundtruth.txt -> a rosbag2 with images, camera_info and ground truth.

    ros2 run siamtpn_ros seq2bag SEQUENCE_DIR OUTPUT_BAG [--fps 30] [--format bgr8|rgb8|jpeg]
                                 [--storage sqlite3|mcap]

SEQUENCE_DIR holds the frames (directly or in img/) and groundtruth.txt (x,y,w,h per line, commas,
tabs or spaces; NaN lines for frames without the target), as OTB, UAV123 and GOT-10k publish them.
Topics: /camera/image_raw (sensor_msgs/Image, or /camera/image_raw/compressed with --format jpeg),
/camera/camera_info and /groundtruth (vision_msgs/Detection2D with the image's header; zero size
and no results where the target is absent).
"""
import argparse
import math
import os
import sys
from typing import Optional, Sequence

import cv2
import numpy as np
from tqdm import tqdm

from siamtpn_core.sequences import list_frames, read_groundtruth, SequenceError
from .bag_io import BagError, BagWriter, build, STORAGES

IMAGE_TOPIC, INFO_TOPIC, TRUTH_TOPIC = '/camera/image_raw', '/camera/camera_info', '/groundtruth'


def header(time_ns: int, frame_id: str):
    """Build a std_msgs/Header for a time in nanoseconds."""
    sec, nanosec = divmod(time_ns, 1_000_000_000)
    stamp = build('builtin_interfaces/msg/Time', sec=sec, nanosec=nanosec)
    return build('std_msgs/msg/Header', stamp=stamp, frame_id=frame_id)


def image_message(bgr: np.ndarray, head, fmt: str):
    """Image (bgr8/rgb8) or CompressedImage (jpeg) of a BGR frame."""
    if fmt == 'jpeg':
        ok, data = cv2.imencode('.jpg', bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
        return build('sensor_msgs/msg/CompressedImage', header=head, format='jpeg', data=data.reshape(-1))
    pixels = bgr if fmt == 'bgr8' else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    height, width = pixels.shape[:2]
    return build('sensor_msgs/msg/Image', header=head, height=height, width=width, encoding=fmt,
                 step=width * 3, data=np.ascontiguousarray(pixels).reshape(-1))


def camera_info(head, width: int, height: int, hfov_deg: float):
    """Build a pinhole CameraInfo with the given horizontal field of view."""
    fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    k = np.array([fx, 0, width / 2.0, 0, fx, height / 2.0, 0, 0, 1], dtype=np.float64)
    p = np.array([fx, 0, width / 2.0, 0, 0, fx, height / 2.0, 0, 0, 0, 1, 0], dtype=np.float64)
    return build('sensor_msgs/msg/CameraInfo', header=head, width=width, height=height,
                 distortion_model='plumb_bob', d=np.zeros(5), k=k, r=np.eye(3).reshape(-1), p=p)


def groundtruth(head, box: Optional[Sequence[float]], class_id: str = 'target'):
    """Detection2D of a ground-truth box; zero size and no results when the target is absent (None)."""
    msg = build('vision_msgs/msg/Detection2D', header=head, id='groundtruth')
    if box is not None:
        msg.bbox.center.position.x, msg.bbox.center.position.y = box[0] + box[2] / 2, box[1] + box[3] / 2
        msg.bbox.size_x, msg.bbox.size_y = float(box[2]), float(box[3])
        hypothesis = build('vision_msgs/msg/ObjectHypothesisWithPose')
        hypothesis.hypothesis.class_id, hypothesis.hypothesis.score = class_id, 1.0
        msg.results.append(hypothesis)
    return msg


def convert(sequence_dir: str, output: str, fps: float = 30.0, fmt: str = 'bgr8', storage: str = 'sqlite3',
            hfov_deg: float = 60.0, frame_id: str = 'camera', start_ns: int = 1_700_000_000_000_000_000,
            progress: bool = True) -> int:
    """Write the bag; returns the number of frames. Raises SequenceError / BagError with the reason."""
    frames = list_frames(sequence_dir)
    boxes = read_groundtruth(os.path.join(sequence_dir, 'groundtruth.txt'))
    if len(boxes) != len(frames):
        raise SequenceError(f'{sequence_dir}: {len(frames)} frames but {len(boxes)} ground-truth lines')
    period_ns = int(round(1e9 / fps))
    image_topic = IMAGE_TOPIC + '/compressed' if fmt == 'jpeg' else IMAGE_TOPIC
    with BagWriter(output, storage) as bag:
        for index, (path, box) in enumerate(tqdm(list(zip(frames, boxes)), desc='seq2bag', unit='frame',
                                                 disable=not progress)):
            bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if bgr is None:
                raise SequenceError(f'{path}: missing or unreadable frame')
            time_ns = start_ns + index * period_ns
            head = header(time_ns, frame_id)
            bag.write(image_topic, image_message(bgr, head, fmt), time_ns)
            bag.write(INFO_TOPIC, camera_info(head, bgr.shape[1], bgr.shape[0], hfov_deg), time_ns)
            bag.write(TRUTH_TOPIC, groundtruth(head, box), time_ns)
    return len(frames)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of `ros2 run siamtpn_ros seq2bag`."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('sequence', help='folder with frames (or img/) and groundtruth.txt')
    parser.add_argument('output', help='bag folder to create')
    parser.add_argument('--fps', type=float, default=30.0, help='frame rate of the stamps')
    parser.add_argument('--format', choices=('bgr8', 'rgb8', 'jpeg'), default='bgr8')
    parser.add_argument('--storage', choices=sorted(STORAGES), default='sqlite3')
    parser.add_argument('--hfov', type=float, default=60.0, help='horizontal field of view for camera_info')
    parser.add_argument('--frame-id', default='camera')
    args = parser.parse_args(argv)
    try:
        count = convert(args.sequence, args.output, args.fps, args.format, args.storage, args.hfov,
                        args.frame_id)
    except (SequenceError, BagError, ValueError) as exc:
        print(f'seq2bag: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print('seq2bag: interrupted; the bag is incomplete', file=sys.stderr)
        return 130
    print(f'wrote {count} frames to {args.output} ({args.storage})')
    return 0


if __name__ == '__main__':
    sys.exit(main())
