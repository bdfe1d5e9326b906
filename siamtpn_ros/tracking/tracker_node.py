"""tracker_node: follows a target picked by the operator and publishes Detection2D with timing."""
import itertools
import sys
import threading
import time
from dataclasses import dataclass, replace
from typing import List, Optional

import cv2
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2D

from siamtpn_core import Tracker, TrackState
from siamtpn_core.backends.auto import cpu_kind
from siamtpn_core.checkpoint import SHIPPED_MODELS, shipped_model
from siamtpn_core.errors import SiamTPNError
from siamtpn_core.robust import RobustConfig, RobustTracker

from ..common import messages
from . import tracker_parameters as params
from .frame_buffer import FrameBuffer
from .cdr_image import parse_compressed, parse_image, RawCompressedImage
from .frame_admission import MIN_FRAME_SIDE, ResolutionGate, SizeVerdict, StampJudge, too_small
from .head_motion import HeadMotionBuffer
from .transport_losses import TransportLosses
from .image_conversion import (check_pixel_count, compressed_size, compressed_to_rgb, image_to_rgb,
                               ImageConversionError, rgb_to_bgr8_bytes)
from ..common.allocator import HeapTrimmer
from ..common.node_runner import run_node

THROTTLE_S = 2.0
EGO_MOTION_WAIT_S = 0.03  # how long a frame waits for the joint state of its own stamp


@dataclass
class InitRequest:
    """A target to take on a given frame, applied by the inference thread."""

    frame: object
    box: Optional[List[float]]  # None stops tracking


def stamp_of(msg) -> tuple:
    return (msg.header.stamp.sec, msg.header.stamp.nanosec)


# Latched: a late subscriber (the PTZ controller, a UI) learns the current state at once.
STATE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


class TrackerNode(Node):
    """Sensor-data image subscription, SiamTPN on the newest frame, target set by parameter or topic."""

    def __init__(self) -> None:
        super().__init__('tracker_node')
        params.declare(self)
        get = self._param
        self.tracker = self._load_tracker()
        self.frames = FrameBuffer()
        self._lock = threading.Lock()
        self._pending = None
        self._init_request: Optional[InitRequest] = None
        self._dropped = 0
        self._received = 0  # frames that reached the node (DDS lost the rest of what was sent)
        self._heap = HeapTrimmer()
        self._transport = TransportLosses()
        self._refused = 0  # frames not trackable: malformed, too small or too large, of a stray size
        self._resolution = ResolutionGate(get('resolution_change_frames'))
        self._stamps = StampJudge()
        self._target_ids = itertools.count(1)
        self._target_id = ''
        self._frame_size: Optional[tuple] = None
        self._transport_ms: Optional[float] = None  # of the frame being processed
        self._head = HeadMotionBuffer()
        self._last_view = None  # the camera's view at the last tracked frame (ego-motion)
        self._published_state: Optional[TrackState] = None

        self._inference_group = MutuallyExclusiveCallbackGroup()
        self._frames_group = MutuallyExclusiveCallbackGroup()
        self._control_group = MutuallyExclusiveCallbackGroup()
        self.det_pub = self.create_publisher(Detection2D, '~/detection', 10)
        self.timing_pub = self.create_publisher(DiagnosticArray, '~/timing', 10)
        self.debug_pub = self.create_publisher(Image, '~/debug_image', 1)
        self.state_pub = self.create_publisher(String, '~/state', STATE_QOS)
        qos = QoSProfile(depth=1, history=qos_profile_sensor_data.history,
                         durability=qos_profile_sensor_data.durability,
                         reliability=ReliabilityPolicy.RELIABLE if get('image_reliability') == 'reliable'
                         else ReliabilityPolicy.BEST_EFFORT)
        # Frames arrive as raw bytes (cdr_image reads them without copying the pixels).
        if get('compressed'):
            # image_transport's convention: <image topic after remapping>/compressed
            topic = self.resolve_topic_name('image') + '/compressed'
            self._parse = parse_compressed
            self.create_subscription(CompressedImage, topic, self._on_frame, qos,
                                     callback_group=self._frames_group, raw=True)
        else:
            self._parse = parse_image
            self.create_subscription(Image, 'image', self._on_frame, qos, callback_group=self._frames_group,
                                     raw=True)
        self.create_subscription(Detection2D, '~/init', self._on_init, 10, callback_group=self._control_group)
        if isinstance(self.tracker, RobustTracker) and get('ego_motion'):
            self.create_subscription(JointState, 'joint_states', self._on_joints, 50,
                                     callback_group=self._frames_group)
            self.create_subscription(CameraInfo, 'camera_info', self._on_camera_info, 10,
                                     callback_group=self._frames_group)
        self.create_service(Trigger, '~/stop', self._on_stop, callback_group=self._control_group)
        self._work = self.create_guard_condition(self._process, callback_group=self._inference_group)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._publish_state(TrackState.IDLE)
        self.get_logger().info(f'tracker ready ({get("tracker_mode")} mode): {self.tracker.settings()}')

    def _param(self, name: str):
        return self.get_parameter(name).value

    def _slack(self, name: str) -> Optional[float]:
        """Return a slack parameter's value, or None (the rule off) where it is negative."""
        value = self._param(name)
        return value if value >= 0 else None

    def _load_tracker(self) -> Tracker:
        weights = self._param('weights')
        for name in params.DEFAULTS:
            reason = params.check_value(name, self._param(name))
            if reason:
                raise SiamTPNError(f'parameter {reason}')
        if not weights:
            weights = str(shipped_model(self._param('model')))
            self.get_logger().info(f"parameter 'weights' is empty: loading the {self._param('model')} model "
                                   f'{weights}')
        else:
            self.get_logger().info(f'loading weights {weights}')
        reason = params.check_backend(self._param('backend'), self._param('precision'))
        if reason:
            raise SiamTPNError(f'parameter {reason}')
        settings = {k: self._param(k) for k in ('search_size', 'template_size', 'search_factor',
                                                'template_factor', 'hanning_factor', 'score_threshold',
                                                'lost_after_frames', 'crop')}
        settings = {k: v for k, v in settings.items() if not (k in params.CHECKPOINT_CROPS and v == 0)}
        if self._param('tracker_mode') == 'robust':
            settings['robust'] = RobustConfig(motion=self._param('robust_motion'),
                                              distractors=self._param('robust_distractors'),
                                              redetect=self._param('robust_redetect'),
                                              window_influence=self._param('robust_window_influence'),
                                              size_penalty=self._param('robust_size_penalty'),
                                              own_slack=self._slack('robust_own_slack'),
                                              tint_slack=self._slack('robust_tint_slack'),
                                              target_model=self._param('robust_target_model'),
                                              ego_motion=self._param('ego_motion'))
        kind = RobustTracker if self._param('tracker_mode') == 'robust' else Tracker
        try:
            tracker = kind.from_checkpoint(weights, backend=self._param('backend'),
                                           threads=self._param('threads'),
                                           precision=self._param('precision'), **settings)
        except ValueError as exc:
            raise SiamTPNError(f"parameter 'weights' ({weights}): {exc}") from None
        if 'auto' in (self._param('backend'), self._param('precision')):
            kind = cpu_kind()
            self.get_logger().info(f'backend {self._param("backend")}, precision {self._param("precision")}: '
                                   f'running {tracker.backend.name} {tracker.backend.precision} '
                                   f'(CPU kind {kind.name}: {kind.reason})')
        return tracker

    # --- frames (frames group): cheap, never blocks on inference -------------------------------
    def _on_frame(self, raw: bytes, info: dict) -> None:
        with self._lock:
            self._received += 1
            self._transport.record(info.get('publication_sequence_number'))
        try:
            msg = self._parse(raw)
            self._check_frame_size(msg)
        except ImageConversionError as exc:
            self._refuse(f'frame refused: {exc}')
            return
        transport_ms = self._judged_age_ms(msg)  # stamp -> here: DDS and the executor, before any waiting
        self.frames.push(stamp_of(msg), msg)
        with self._lock:
            if self._pending is not None:
                self._dropped += 1
            self._pending = (msg, transport_ms)
        self._work.trigger()

    def _on_joints(self, msg: JointState) -> None:
        names = list(msg.name)
        pan, tilt = self._param('pan_joint'), self._param('tilt_joint')
        if pan in names and tilt in names and len(msg.position) == len(names):
            self._head.push_joints(messages.seconds_of(msg.header), msg.position[names.index(pan)],
                                   msg.position[names.index(tilt)])

    def _on_camera_info(self, msg: CameraInfo) -> None:
        k = msg.k
        self._head.push_intrinsics(messages.seconds_of(msg.header), k[0], k[4], k[2], k[5])

    def _check_frame_size(self, msg) -> None:
        height, width = self._frame_hw(msg)
        check_pixel_count(width, height, self._param('max_image_pixels'))
        if too_small(height, width):
            raise ImageConversionError(f'{width}x{height} is too small to track in '
                                       f'(sides of at least {MIN_FRAME_SIDE} px)')

    def _refuse(self, reason: str) -> None:
        with self._lock:
            self._refused += 1
        self.get_logger().warning(reason, throttle_duration_sec=THROTTLE_S)

    # --- target setting (control group) -------------------------------------------------------
    def _on_set_parameters(self, parameters) -> SetParametersResult:
        for parameter in parameters:
            reason = self._check_parameter(parameter)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        for parameter in parameters:
            if parameter.name in ('score_threshold', 'lost_after_frames'):
                self._update_tracker_config(parameter.name, parameter.value)
            if parameter.name == 'resolution_change_frames':
                self._resolution.frames_to_restart = parameter.value
        return SetParametersResult(successful=True, reason='target taken' if any(
            p.name == 'target_box' for p in parameters) else '')

    def _check_parameter(self, parameter) -> Optional[str]:
        if parameter.name == 'target_box':
            return self._request_target(parameter)
        if parameter.name in params.RESTART_ONLY:
            return f'{parameter.name} cannot change while running: restart the node'
        return params.check_value(parameter.name, parameter.value)

    def _request_target(self, parameter) -> Optional[str]:
        box, reason = params.parse_target_box(parameter)
        if reason:
            return reason
        if not box:
            self._queue_init(InitRequest(None, None))
            return None
        frame = self.frames.latest()
        if frame is None:
            return 'no frame received yet: cannot set a target'
        return self._queue_target(frame, box)

    def _queue_target(self, frame, box: List[float]) -> Optional[str]:
        try:
            height, width = self._frame_hw(frame)
        except ImageConversionError as exc:
            return f'latest frame unusable: {exc}'
        reason = params.check_box_in_frame(box, width, height, self.tracker.config.min_side)
        if reason is None:
            self._queue_init(InitRequest(frame, box))
        return reason

    def _on_init(self, msg: Detection2D) -> None:
        box = messages.box_from_detection(msg)
        if box[2] == 0 or box[3] == 0:
            self._queue_init(InitRequest(None, None))
            return
        frame = self.frames.find(stamp_of(msg)) or self.frames.latest()
        if frame is None:
            self.get_logger().warning('~/init ignored: no frame received yet')
            return
        reason = self._queue_target(frame, box)
        if reason:
            self.get_logger().warning(f'~/init refused: {reason}')

    def _on_stop(self, request, response):
        self._queue_init(InitRequest(None, None))
        response.success, response.message = True, 'tracking stopped'
        return response

    def _queue_init(self, request: InitRequest) -> None:
        with self._lock:
            self._init_request = request
        self._work.trigger()

    def _update_tracker_config(self, name: str, value) -> None:
        self.tracker.config = replace(self.tracker.config, **{name: value})

    # --- inference (inference group) ----------------------------------------------------------
    def _process(self) -> None:
        with self._lock:
            request, self._init_request = self._init_request, None
            pending, self._pending = self._pending, None
        if request is not None:
            self._apply_init(request)
            self._note_state()
        if pending is not None:
            msg, self._transport_ms = pending
            try:
                self._track_frame(msg)
            except (ValueError, SiamTPNError) as exc:  # e.g. a payload that does not decode
                self._refuse(f'frame refused: {exc}')
            self._heap.maybe_trim()

    def _apply_init(self, request: InitRequest) -> None:
        if request.box is None:
            self.tracker.reset()
            self._target_id = ''
            self.get_logger().info('tracking stopped')
            return
        try:
            image = self._to_rgb(request.frame)
            self.tracker.init(image, request.box)
        except ValueError as exc:
            self.get_logger().warning(f'target not taken: {exc}')
            return
        self._frame_size = image.shape[:2]
        self._last_view = self._head.view_at(messages.seconds_of(request.frame.header))
        self._target_id = str(next(self._target_ids))
        self.get_logger().info(f'target {self._target_id} set: {request.box}')

    def _track_frame(self, msg) -> None:
        start = time.perf_counter()
        age_ms = self._judged_age_ms(msg)
        max_age = self._param('max_frame_age_ms')
        if max_age > 0 and age_ms is not None and age_ms > max_age:
            with self._lock:
                self._dropped += 1
            self.get_logger().warning(f'dropping a frame {age_ms:.0f} ms old (max_frame_age_ms {max_age})',
                                      throttle_duration_sec=THROTTLE_S)
            return
        image = self._to_rgb(msg)
        converted = time.perf_counter()
        if self.tracker.state is not TrackState.IDLE and not self._follow_resolution(image.shape[:2]):
            return
        if self.tracker.state is TrackState.IDLE:
            self._publish_timing(msg, start, converted, converted, converted, None)
            return
        result = self._track(image, msg.header)
        tracked = time.perf_counter()
        if self._confident(result):
            self.det_pub.publish(messages.detection(msg.header, result.box_xywh, result.score,
                                                    self._param('class_id'), self._target_id))
        if self._param('publish_debug_image'):
            self._publish_debug(msg.header, image, result)
        done = time.perf_counter()
        self._publish_timing(msg, start, converted, tracked, done, result)

    def _track(self, image: np.ndarray, header):
        if isinstance(self.tracker, RobustTracker):
            stamp = messages.seconds_of(header)
            if self._param('ego_motion'):
                self._head.wait_for_joints(stamp, EGO_MOTION_WAIT_S)
            view = self._head.view_at(stamp)
            motion = (self._last_view, view) if view is not None and self._last_view is not None else None
            self._last_view = view
            result = self.tracker.track(image, camera_motion=motion)
        else:
            result = self.tracker.track(image)
        self._note_state()
        return result

    def _confident(self, result) -> bool:
        """Whether the frame's box is published.

        The robust state says so itself; with the official tracker the frame's score must also
        reach the threshold.
        """
        if result.state is not TrackState.TRACKING:
            return False
        return isinstance(self.tracker, RobustTracker) or result.score >= self.tracker.config.score_threshold

    def _note_state(self) -> None:
        """Publish the tracker's state on ~/state when it changed."""
        if self.tracker.state is not self._published_state:
            self._publish_state(self.tracker.state)

    def _publish_state(self, state: TrackState) -> None:
        self._published_state = state
        self.state_pub.publish(String(data=state.value))

    def _follow_resolution(self, size: tuple) -> bool:
        """Adapt the track to a frame of another size; False when the frame is to be skipped."""
        decision = self._resolution.decide(self._frame_size, size)
        if decision.verdict is SizeVerdict.RESCALE:
            self.get_logger().info(f'resolution changed {self._frame_size} -> {size} (same aspect ratio): '
                                   'track rescaled')
            self.tracker.rescale(*decision.scale)
            self._frame_size = size
        elif decision.verdict is SizeVerdict.IGNORE:
            self._refuse(f'frame of {size[1]}x{size[0]} ignored while tracking at '
                         f'{self._frame_size[1]}x{self._frame_size[0]} (a stray frame?)')
            return False
        elif decision.verdict is SizeVerdict.RESTART:
            self.get_logger().warning(
                f'resolution changed {self._frame_size} -> {size} for {self._resolution.frames_to_restart} '
                'frames in a row: tracking stopped, set the target again')
            self.tracker.reset()
            self._target_id = ''
            self._note_state()
        return True

    def _publish_timing(self, msg, start, converted, tracked, done, result) -> None:
        latency = self._judged_age_ms(msg)
        with self._lock:
            dropped, refused, received = self._dropped, self._refused, self._received
            lost = self._transport.lost
        values = {'preprocess_ms': (converted - start) * 1e3, 'inference_ms': (tracked - converted) * 1e3,
                  'postprocess_ms': (done - tracked) * 1e3, 'total_ms': (done - start) * 1e3,
                  'latency_ms': latency if latency is not None else float('nan'),
                  'transport_ms': self._transport_ms if self._transport_ms is not None else float('nan'),
                  'dropped_frames': dropped, 'refused_frames': refused, 'received_frames': received,
                  'lost_frames': lost,
                  'state': (result.state if result else TrackState.IDLE).value,
                  'score': float(result.score) if result else 0.0,
                  'target_id': self._target_id, 'backend': self.tracker.backend.name,
                  'precision': self.tracker.backend.precision}
        self.timing_pub.publish(messages.timing(msg.header, self.get_name(), values))

    def _publish_debug(self, header, image: np.ndarray, result) -> None:
        canvas = np.ascontiguousarray(image)
        x, y, w, h = (int(round(v)) for v in result.box_xywh)
        colour = (0, 255, 0) if result.state is TrackState.TRACKING else (255, 0, 0)
        cv2.rectangle(canvas, (x, y), (x + w, y + h), colour, 2)
        cv2.putText(canvas, f'{result.state.value} {result.score:.2f}', (x, max(12, y - 4)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, colour, 1)
        height, width = canvas.shape[:2]
        self.debug_pub.publish(Image(header=header, height=height, width=width, encoding='bgr8',
                                     step=width * 3, data=rgb_to_bgr8_bytes(canvas)))

    def _judged_age_ms(self, msg) -> Optional[float]:
        """Return the frame's age on this node's clock (None: no stamp, or another clock's)."""
        age_ms = self._age_ms(msg)
        if self._stamps.first_foreign(age_ms):
            self.get_logger().warning(
                f'frame stamps are {age_ms / 1000:.0f} s off this node\'s clock: they come from another '
                'clock (a camera driver stamping with its own, or a replay). Frame ages are no longer '
                'judged for such frames; for a replay publishing /clock run with use_sim_time:=true, or set '
                'max_frame_age_ms:=0.0 to turn age checks off.')
        return self._stamps.plausible(age_ms)

    def _age_ms(self, msg) -> Optional[float]:
        stamp = msg.header.stamp
        if stamp.sec == 0 and stamp.nanosec == 0:
            return None
        now = self.get_clock().now().nanoseconds
        return (now - (stamp.sec * 1_000_000_000 + stamp.nanosec)) / 1e6

    def _to_rgb(self, msg) -> np.ndarray:
        limit = self._param('max_image_pixels')
        if isinstance(msg, RawCompressedImage):
            return compressed_to_rgb(msg.format, msg.data, limit)
        return image_to_rgb(msg.height, msg.width, msg.encoding, msg.step, msg.data, msg.is_bigendian,
                            limit)

    def _frame_hw(self, msg) -> tuple:
        if isinstance(msg, RawCompressedImage):
            width, height = compressed_size(msg.data)
            return height, width
        if msg.height == 0 or msg.width == 0:
            raise ImageConversionError('frame has zero size')
        return msg.height, msg.width


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of `ros2 run siamtpn_ros tracker_node`."""
    argv = sys.argv if args is None else args
    if '--help' in argv or '-h' in argv:
        models = ', '.join(f'{name} ({path})' for name, path in SHIPPED_MODELS.items())
        print('usage: tracker_node [--ros-args [-p weights:=/path/ckpt.pth.tar | -p model:=fast] '
              '-r image:=/camera/image_raw]\n'
              f'without weights, the shipped model `model` names: {models}\n'
              f"parameters: {', '.join(params.DEFAULTS)}, target_box")
        return 0
    # The network releases the GIL inside each op and takes it back between ops; with the default
    # 5 ms switch interval, the frame and executor threads would make it wait up to 5 ms each time.
    sys.setswitchinterval(0.0002)
    # Three threads: frames, inference and control each have a callback group of their own.
    return run_node('tracker_node', argv, TrackerNode, lambda: MultiThreadedExecutor(num_threads=3))


if __name__ == '__main__':
    sys.exit(main())
