"""Recorded video for the digital PTZ camera: a folder of frames or a bag, read frame by frame (no rclpy).

A source has a length, a frame size, the RGB frame at an index and the target's box there (None when
the recording has none). Frames are decoded when asked for, the last one kept: the simulator shows
each frame one or more times, in order.
"""
import os
import pathlib
from typing import Dict, Iterator, List, Optional, Tuple

import cv2
import numpy as np

from siamtpn_core.sequences import Box, list_frames, read_groundtruth, read_rgb, SequenceError
from ..bags.bag_io import detection_box, read_messages, stamp_ns, topics
from ..tracking.image_conversion import compressed_to_rgb, image_to_rgb

IMAGE_TOPIC = '/camera/image_raw'
COMPRESSED_TOPIC = IMAGE_TOPIC + '/compressed'
TRUTH_TOPIC = '/groundtruth'


class FrameSource:
    """The interface: `len`, `frame_size` (width, height), `frame(i)` (RGB), `box(i)`, `name`."""

    name = ''
    frame_size: Tuple[int, int] = (0, 0)

    def __len__(self) -> int:
        raise NotImplementedError

    def frame(self, index: int) -> np.ndarray:
        """Return the RGB frame at `index`, at `frame_size`."""
        raise NotImplementedError

    def box(self, index: int) -> Box:
        """Return the target's box at `index` (x, y, w, h), or None."""
        raise NotImplementedError


def _sized(image: np.ndarray, size: Tuple[int, int]) -> np.ndarray:
    """Return the image at `size`: a recording that changes resolution is shown at its first one."""
    if (image.shape[1], image.shape[0]) == size:
        return image
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA)


class FolderSource(FrameSource):
    """`folder`/img/000001.jpg ... with `folder`/groundtruth.txt (x,y,w,h per line; optional)."""

    def __init__(self, folder: str) -> None:
        self.folder = pathlib.Path(folder)
        self.name = self.folder.name
        self.paths = list_frames(self.folder)
        truth = self.folder / 'groundtruth.txt'
        self.boxes: List[Box] = read_groundtruth(truth) if truth.is_file() else [None] * len(self.paths)
        if len(self.boxes) != len(self.paths):
            raise SequenceError(f'{self.folder}: {len(self.paths)} frames but {len(self.boxes)} '
                                'ground-truth lines')
        first = read_rgb(self.paths[0])
        self.frame_size = (first.shape[1], first.shape[0])
        self._cached: Tuple[int, np.ndarray] = (0, first)

    def __len__(self) -> int:
        return len(self.paths)

    def frame(self, index: int) -> np.ndarray:
        """Return the RGB frame at `index` (decoded once while it is shown)."""
        if self._cached[0] != index:
            self._cached = (index, _sized(read_rgb(self.paths[index]), self.frame_size))
        return self._cached[1]

    def box(self, index: int) -> Box:
        """Return the ground-truth box at `index`, or None."""
        return self.boxes[index]


def _decode(msg) -> np.ndarray:
    if hasattr(msg, 'encoding'):
        return image_to_rgb(msg.height, msg.width, msg.encoding, msg.step, msg.data)
    return compressed_to_rgb(msg.format, msg.data)


class BagSource(FrameSource):
    """A bag's `/camera/image_raw` (or `.../compressed`) frames with `/groundtruth` when it has one.

    Boxes are matched to frames by header stamp. The frames are read in one pass, opened again when
    playback starts over.
    """

    def __init__(self, path: str) -> None:
        self.path, self.name = path, pathlib.Path(path).name
        available = topics(path)
        self.topic = IMAGE_TOPIC if available.get(IMAGE_TOPIC, ('', 0))[1] else COMPRESSED_TOPIC
        if not available.get(self.topic, ('', 0))[1]:
            found = ', '.join(sorted(available)) or 'none'
            raise SequenceError(f'{path}: no frames on {IMAGE_TOPIC} or {COMPRESSED_TOPIC} (topics: {found})')
        truth: Dict[int, Box] = {}
        self.stamps: List[int] = []
        for topic, _, msg, _ in read_messages(path, [self.topic, TRUTH_TOPIC]):
            if topic == TRUTH_TOPIC:
                truth[stamp_ns(msg)] = detection_box(msg) if len(msg.results) else None
            else:
                self.stamps.append(stamp_ns(msg))
        self.boxes = [truth.get(stamp) for stamp in self.stamps]
        self._reader: Optional[Iterator] = None
        self._next = 0
        self._cached: Tuple[int, Optional[np.ndarray]] = (-1, None)
        first = self.frame(0)
        self.frame_size = (first.shape[1], first.shape[0])
        self._cached = (0, first)

    def __len__(self) -> int:
        return len(self.stamps)

    def frame(self, index: int) -> np.ndarray:
        """Return the RGB frame at `index`, reading the bag forwards (from its start again if need be)."""
        if self._cached[0] == index:
            return self._cached[1]
        if self._reader is None or index < self._next:
            self._reader, self._next = read_messages(self.path, [self.topic]), 0
        while self._next <= index:
            _, _, msg, _ = next(self._reader)
            self._next += 1
        image = _decode(msg)
        self._cached = (index, _sized(image, self.frame_size) if self.frame_size[0] else image)
        return self._cached[1]

    def box(self, index: int) -> Box:
        """Return the `/groundtruth` box of the frame at `index`, or None."""
        return self.boxes[index]


def is_bag(path: str) -> bool:
    """Whether `path` is a rosbag2 (a folder with metadata.yaml, or an .mcap / .db3 file)."""
    if os.path.isdir(path):
        return os.path.isfile(os.path.join(path, 'metadata.yaml'))
    return path.endswith(('.mcap', '.db3'))


def open_source(path: str) -> FrameSource:
    """Open a sequence folder or a bag; SequenceError (a ValueError) says why it cannot be used."""
    if not os.path.exists(path):
        raise SequenceError(f'{path}: no such sequence folder or bag')
    return BagSource(path) if is_bag(path) else FolderSource(path)
