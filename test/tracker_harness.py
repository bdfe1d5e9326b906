"""A tracker_node under test, fed one frame at a time over DDS, and image message builders."""
import os
import struct
import tempfile
import time
import zlib
from typing import Callable, Optional, Tuple, Union

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image
from vision_msgs.msg import Detection2D

from ros_harness import Client, start_node, stop_node
from siamtpn_ros.common.messages import timing_values

RELIABLE = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def packed_yuv422(rgb: np.ndarray, order: str) -> np.ndarray:
    """RGB (even width) to packed 4:2:2 bytes, HxWx2: `order` 'uyvy' (ROS yuv422) or 'yuyv'."""
    # BT.601 video range, what OpenCV's (and cameras') packed 4:2:2 decoders expect.
    matrix = np.array([[65.481, 128.553, 24.966], [-37.797, -74.203, 112.0], [112.0, -93.786, -18.214]])
    yuv = (rgb.astype(np.float32) @ matrix.T.astype(np.float32)) / 255.0 + np.float32([16, 128, 128])
    y = yuv[..., 0]
    u = (yuv[:, 0::2, 1] + yuv[:, 1::2, 1]) / 2
    v = (yuv[:, 0::2, 2] + yuv[:, 1::2, 2]) / 2
    height, width = y.shape
    out = np.empty((height, width * 2), np.float32)
    first, second = (1, 3) if order == 'uyvy' else (0, 2)
    chroma_u, chroma_v = (0, 2) if order == 'uyvy' else (1, 3)
    out[:, first::4], out[:, second::4] = y[:, 0::2], y[:, 1::2]
    out[:, chroma_u::4], out[:, chroma_v::4] = u, v
    return np.clip(np.rint(out), 0, 255).astype(np.uint8).reshape(height, width, 2)


def encode(rgb: np.ndarray, encoding: str, pad: int = 0) -> Image:
    """Build an Image message of the RGB frame in `encoding`, rows padded by `pad` bytes."""
    conversions = {'rgb8': None, 'bgr8': cv2.COLOR_RGB2BGR, 'rgba8': cv2.COLOR_RGB2RGBA,
                   'bgra8': cv2.COLOR_RGB2BGRA, 'mono8': cv2.COLOR_RGB2GRAY}
    if encoding in ('yuv422', 'yuyv'):
        pixels = packed_yuv422(rgb, 'uyvy' if encoding == 'yuv422' else 'yuyv')
    else:
        code = conversions[encoding]
        pixels = rgb if code is None else cv2.cvtColor(rgb, code)
    height, width = pixels.shape[:2]
    rows = pixels.reshape(height, -1)
    padded = np.zeros((height, rows.shape[1] + pad), np.uint8)
    padded[:, :rows.shape[1]] = rows
    return Image(height=height, width=width, encoding=encoding, step=padded.shape[1], data=padded.tobytes())


def png_declaring(width: int, height: int) -> bytes:
    """Build a small, valid PNG whose header declares width x height (a bomb when large)."""
    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack('>I', len(body)) + kind + body + struct.pack('>I', zlib.crc32(kind + body))
    rows = zlib.compress(b'\0' * (width * 3 + 1) * 64, 9)  # 64 rows of zeros
    header = struct.pack('>IIBBBBB', width, height, 8, 2, 0, 0, 0)
    return b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', header) + chunk(b'IDAT', rows) + chunk(b'IEND', b'')


def as_rgb_seen_by_node(rgb: np.ndarray, encoding: str) -> np.ndarray:
    """Return the RGB content a frame keeps after encoding (grey for mono8, 4:2:2 chroma for YUV)."""
    if encoding == 'mono8':
        return cv2.cvtColor(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), cv2.COLOR_GRAY2RGB)
    if encoding == 'yuv422':
        return cv2.cvtColor(packed_yuv422(rgb, 'uyvy'), cv2.COLOR_YUV2RGB_UYVY)
    if encoding == 'yuyv':
        return cv2.cvtColor(packed_yuv422(rgb, 'yuyv'), cv2.COLOR_YUV2RGB_YUYV)
    return rgb


def tracker_parameters(weights: Optional[Union[str, os.PathLike]], **parameters) -> dict:
    """Return the parameters the tracker tests start tracker_node with; `weights` None: the default model."""
    # torch and the official tracker: the exact reference the tests compare boxes with (the node's
    # defaults are the fastest backend and the robust mode, tested on their own)
    return {'backend': 'torch', 'tracker_mode': 'official', 'image_reliability': 'reliable',
            'score_threshold': 0.0,
            'max_frame_age_ms': 0.0,
            **({} if weights is None else {'weights': str(weights)}), **parameters}


class TrackerClient:
    """A client that feeds a running tracker_node (images on /test/image) one frame at a time (lockstep)."""

    def __init__(self, output: Optional[Callable[[], str]] = None) -> None:
        """`output`, if given, returns what the node has written so far (for failures and `close`)."""
        self._output = output or (lambda: '')
        self.client = Client('tracker_test_client')
        node = self.client.node
        self.detections, self.timings = [], []
        node.create_subscription(Detection2D, '/tracker_node/detection', self.detections.append, RELIABLE)
        node.create_subscription(DiagnosticArray, '/tracker_node/timing', self.timings.append, RELIABLE)
        self.image_pub = node.create_publisher(Image, '/test/image', RELIABLE)
        self.compressed_pub = node.create_publisher(CompressedImage, '/test/image/compressed', RELIABLE)
        self.init_pub = node.create_publisher(Detection2D, '/tracker_node/init', RELIABLE)
        self.stamp = (0, 0)  # (sec, nanosec) of the last frame published, on the wall clock
        ready = self.client.spin_until(lambda: self.image_pub.get_subscription_count() > 0
                                       or self.compressed_pub.get_subscription_count() > 0, 60)
        assert ready, f'tracker_node did not subscribe:\n{self.close()}'
        self._warm_up()

    def _warm_up(self) -> None:
        """Publish blank frames until one is answered (discovery complete both ways), then drain them.

        The blanks are unstamped (never judged stale) and told apart by their frame_id, which each
        timing repeats. Blanks sent before the first answer may still be answered after it: one last
        blank is sent and its own timing awaited. The node answers its frames in order, so no blank's
        timing can come after that one's, and the tests start from an empty `timings`.
        """
        blank = np.zeros((64, 64, 3), np.uint8)
        msg = encode(blank, 'rgb8')
        if self.compressed_pub.get_subscription_count() > 0:
            msg = CompressedImage(format='png', data=cv2.imencode('.png', blank)[1].tobytes())
        publisher = self.compressed_pub if isinstance(msg, CompressedImage) else self.image_pub
        for attempt in range(60):
            msg.header.frame_id = f'warm-up {attempt}'
            publisher.publish(msg)
            if self.client.spin_until(lambda: len(self.timings) > 0, 0.5):
                break
        assert self.timings, f'tracker_node never answered a frame:\n{self.close()}'
        msg.header.frame_id = 'warm-up last'
        publisher.publish(msg)
        last = self.client.spin_until(lambda: self.timings[-1].header.frame_id == msg.header.frame_id, 30)
        assert last, f'tracker_node did not answer the last warm-up frame in 30 s:\n{self.close()}'
        self.timings.clear()

    def publish(self, msg, wait_timing: bool = True, stamp: Optional[Tuple[int, int]] = None) -> dict:
        """Publish one frame stamped `stamp` (sec, nanosec; default now); wait for its timing if tracking.

        The timing returned is this frame's own (its header's stamp and frame_id are the frame's).
        """
        self.stamp = stamp or divmod(time.time_ns(), 1_000_000_000)
        (msg.header.stamp.sec, msg.header.stamp.nanosec), msg.header.frame_id = self.stamp, 'camera'
        count = len(self.timings)
        (self.compressed_pub if isinstance(msg, CompressedImage) else self.image_pub).publish(msg)
        if wait_timing:
            def own(timing: DiagnosticArray) -> bool:
                header = timing.header
                return (header.stamp.sec, header.stamp.nanosec) == self.stamp and header.frame_id == 'camera'
            assert self.client.spin_until(lambda: any(map(own, self.timings[count:])), 30), (
                f'no timing for the frame stamped {self.stamp} in 30 s')
            return timing_values(next(filter(own, self.timings[count:])))
        self.client.spin_for(0.2)
        return {}

    def set_target(self, box) -> tuple:
        result = self.client.set_parameters('tracker_node', {'target_box': box})[0]
        return result.successful, result.reason

    def last_box(self) -> tuple:
        det = self.detections[-1]
        return (det.bbox.center.position.x, det.bbox.center.position.y, det.bbox.size_x, det.bbox.size_y)

    def close(self) -> str:
        """Close the client; return the node's output so far."""
        self.client.close()
        return self._output()


class TrackerUnderTest(TrackerClient):
    """A tracker_node the harness starts as a process of its own (`start_node`), and its client."""

    def __init__(self, env: dict, weights, **parameters) -> None:
        """`weights` None starts the node without the parameter (on the default model)."""
        log = tempfile.NamedTemporaryFile(prefix='tracker_node_', suffix='.log', delete=False)
        log.close()
        self.process = start_node('tracker_node', env, tracker_parameters(weights, **parameters),
                                  remaps=['image:=/test/image'], log_path=log.name)
        super().__init__()

    def close(self) -> str:
        """Close the client, stop the node as Ctrl-C would; return its output."""
        self.client.close()
        try:
            return stop_node(self.process)
        finally:
            os.unlink(self.process.log_path)


def expected_centre_size(box) -> tuple:
    x, y, w, h = box
    return (x + w / 2.0, y + h / 2.0, w, h)
