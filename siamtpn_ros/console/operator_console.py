"""operator_console: a web page of the camera with the tracker's box; a box dragged on it sets the target.

    ros2 run siamtpn_ros operator_console --ros-args -r image:=/camera/image_raw
    # then open http://127.0.0.1:8080/
    # (for other machines: -p host:=0.0.0.0 -p token:=SECRET, and open /?token=SECRET)

The target goes to the tracker through its own interface: a vision_msgs/Detection2D on `<tracker>/init`
stamped with the frame the operator drew on; stop is `<tracker>/stop`. The console learns what the
tracker made of it from `<tracker>/timing`, `/detection`, `/state` and the warnings it logs. Manual
pan, tilt, zoom and click-to-centre go to `<controller>/manual` and `/centre` (see head_control).
"""
import collections
import sys
import threading
from typing import Deque, List, Optional, Tuple

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Log, ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2D

from ..common import messages
from ..common.node_runner import run_node
from ..tracking.image_conversion import ImageConversionError
from . import access
from .frame_view import encode_view, frame_stamp, RecentFrames, Stamp, ViewFrame
from .head_control import HeadControl
from .tracker_status import FrameResult, TargetRequest, TrackerStatus
from .web_server import ServerSettings, Unavailable, WebServer

DEFAULTS = {
    'host': ('127.0.0.1', 'address to serve on; one other machines reach needs a token'),
    'port': (8080, 'TCP port (0: any free port, named in the log)'),
    'token': ('', 'secret the page must present (?token= in its URL); required off loopback'),
    'max_fps': (10.0, 'frames a second sent to each page at most'),
    'tracker': ('tracker_node', "the tracker node's name (with its namespace, if any)"),
    'compressed': (False, 'subscribe to image/compressed (jpeg, png) instead of image'),
    'image_reliability': ('best_effort', 'image QoS reliability: best_effort or reliable'),
    'max_width': (1280, 'wider frames are scaled down to this width for the page'),
    'jpeg_quality': (80, 'JPEG quality of the view (10-100)'),
    'max_image_pixels': (4096 * 4096, 'frames of more pixels are not shown (compressed: before decoding)'),
    'controller': ('ptz_controller_node', "the PTZ controller's name, which takes the manual commands"),
    'manual_rate_deg_s': (30.0, 'pan and tilt speed of a held key or button at zoom 1 (divided by the zoom)'),
    'manual_zoom_rate': (0.4, 'zoom speed of a held key or button (1/s)'),
    'pan_joint': ('pan_joint', "the head's joint names in joint_states and the manual commands"),
    'tilt_joint': ('tilt_joint', ''),
    'zoom_joint': ('zoom_joint', ''),
}
SHOWN_KEPT = 300     # frames sent to pages that a target may still be drawn on (20 s at 15 Hz)
LIVE_TRACKER_S = 1.0  # while timing came this recently, the view waits for the tracker's result on a frame
STATE_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)
THROTTLE_S = 5.0


def check_parameters(values: dict) -> List[str]:
    """Every reason the parameter values are unusable."""
    reasons = []
    if not 0 <= values['port'] <= 65535:
        reasons.append('port must be in 0..65535')
    if not 0 < values['max_fps'] <= 60:
        reasons.append('max_fps must be in (0, 60]')
    if values['max_width'] < 64 or not 10 <= values['jpeg_quality'] <= 100:
        reasons.append('max_width must be >= 64 and jpeg_quality in 10..100')
    if values['image_reliability'] not in ('best_effort', 'reliable'):
        reasons.append("image_reliability must be 'best_effort' or 'reliable'")
    if not values['tracker'].strip('/') or not values['controller'].strip('/'):
        reasons.append('tracker and controller must name the tracker and the PTZ controller nodes')
    if not 0 < values['manual_rate_deg_s'] <= 85 or not 0 < values['manual_zoom_rate'] <= 0.5:
        reasons.append("manual_rate_deg_s must be in (0, 85] and manual_zoom_rate in (0, 0.5] (the "
                       "controller's default max_rate and zoom_max_rate)")
    reason = access.check_serving(values['host'], values['token'])
    if reason:
        reasons.append(reason)
    return reasons


class OperatorConsole(Node):
    """The ROS side of the console: frames and tracker topics in, targets and stops out; serves the page."""

    def __init__(self) -> None:
        super().__init__('operator_console')
        for name, (default, description) in DEFAULTS.items():
            descriptor = ParameterDescriptor(description=description, read_only=True)
            self.declare_parameter(name, default, descriptor)
        self.values = {name: self.get_parameter(name).value for name in DEFAULTS}
        reasons = check_parameters(self.values)
        if reasons:
            raise ValueError('invalid parameters: ' + '; '.join(reasons))
        tracker = '/' + self.values['tracker'].strip('/')
        self._tracker = tracker
        self.frames = RecentFrames()
        self.status_of_tracker = TrackerStatus()
        # (stamp, (width, height), frame_id, sequence number) of each frame sent to a page
        self._shown: Deque[Tuple[Stamp, Tuple[int, int], str, int]] = collections.deque(maxlen=SHOWN_KEPT)
        self._shown_lock = threading.Lock()
        self._shown_sequence = 0
        self._subscribe_image()
        self.create_subscription(DiagnosticArray, f'{tracker}/timing', self._on_timing, 10)
        self.create_subscription(Detection2D, f'{tracker}/detection', self._on_detection, 10)
        self.create_subscription(String, f'{tracker}/state', self._on_state, STATE_QOS)
        self.create_subscription(Log, '/rosout', self._on_log,
                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.init_pub = self.create_publisher(Detection2D, f'{tracker}/init', 10)
        self.stop_client = self.create_client(Trigger, f'{tracker}/stop')
        v = self.values
        self.head = HeadControl(self, '/' + v['controller'].strip('/'),
                                [v['pan_joint'], v['tilt_joint'], v['zoom_joint']], v['manual_rate_deg_s'],
                                v['manual_zoom_rate'])
        self.server = WebServer(self, ServerSettings(self.values['host'], self.values['port'],
                                                     self.values['token'], self.values['max_fps']),
                                self._warn_throttled)
        self.server.start()
        self.get_logger().info(f'operator console for {tracker} at {self.server.url()} '
                               f'(view at up to {self.values["max_fps"]:g} FPS)')

    def _warn_throttled(self, text: str) -> None:
        self.get_logger().warning(text, throttle_duration_sec=THROTTLE_S)

    def _subscribe_image(self) -> None:
        reliable = self.values['image_reliability'] == 'reliable'
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE if reliable
                         else ReliabilityPolicy.BEST_EFFORT)
        if self.values['compressed']:
            topic = self.resolve_topic_name('image') + '/compressed'   # image_transport's convention
            self.create_subscription(CompressedImage, topic, self.frames.push, qos, raw=True)
        else:
            self.create_subscription(Image, 'image', self.frames.push, qos, raw=True)

    # --- the tracker's topics --------------------------------------------------------------------
    def _on_timing(self, msg: DiagnosticArray) -> None:
        if msg.status:
            self.status_of_tracker.on_timing(_stamp(msg.header), messages.timing_values(msg))

    def _on_detection(self, msg: Detection2D) -> None:
        score = msg.results[0].hypothesis.score if msg.results else 0.0
        self.status_of_tracker.on_detection(_stamp(msg.header), messages.box_from_detection(msg), score)

    def _on_state(self, msg: String) -> None:
        self.status_of_tracker.on_state(msg.data)

    def _on_log(self, msg: Log) -> None:
        if msg.level >= Log.WARN and msg.name.replace('.', '/') == self._tracker.strip('/'):
            self.status_of_tracker.on_log(msg.msg)

    # --- what the web server asks (from its own thread) -------------------------------------------
    def next_view(self) -> Optional[Tuple[ViewFrame, Optional[FrameResult]]]:
        """Encode the frame to show next: the newest the tracker has answered for, else the newest."""
        chosen = self._choose_frame()
        if chosen is None or chosen[0] <= self._shown_sequence:
            return None
        sequence, raw = chosen
        self._shown_sequence = sequence
        v = self.values
        try:
            frame = encode_view(raw, v['compressed'], v['max_width'], v['jpeg_quality'],
                                v['max_image_pixels'])
        except ImageConversionError as exc:
            self.get_logger().warning(f'frame not shown: {exc}', throttle_duration_sec=THROTTLE_S)
            return None
        with self._shown_lock:
            self._shown.append((frame.stamp, (frame.width, frame.height), frame.frame_id, sequence))
        return frame, self.status_of_tracker.result_for(frame.stamp)

    def _choose_frame(self) -> Optional[Tuple[int, bytes]]:
        frames = self.frames.snapshot()
        if not frames:
            return None
        age = self.status_of_tracker.timing_age()
        if age is not None and age < LIVE_TRACKER_S:
            for sequence, raw in reversed(frames):
                try:
                    if self.status_of_tracker.result_for(frame_stamp(raw, self.values['compressed'])):
                        return sequence, raw
                except ImageConversionError:
                    continue
        return frames[-1]

    def status(self) -> dict:
        return dict(self.status_of_tracker.summary(), pose=self.head.pose())

    def shown_frame_size(self, stamp: Stamp) -> Optional[Tuple[int, int]]:
        shown = self._find_shown(stamp)
        return shown[1] if shown else None

    def frames_since(self, stamp: Stamp) -> int:
        shown = self._find_shown(stamp)
        return self.frames.count - shown[3] if shown else 0

    def _find_shown(self, stamp: Stamp):
        with self._shown_lock:
            return next((s for s in reversed(self._shown) if s[0] == stamp), None)

    def send_target(self, box: List[float], stamp: Stamp) -> TargetRequest:
        if self.init_pub.get_subscription_count() == 0:
            raise Unavailable(f'nothing subscribes to {self._tracker}/init: is {self._tracker} running?')
        x, y, w, h = (float(v) for v in box)
        header = Header(stamp=Time(sec=stamp[0], nanosec=stamp[1]))
        msg = messages.detection(header, (x, y, w, h), 1.0, 'operator', 'operator')
        shown = self._find_shown(stamp)
        msg.header.frame_id = shown[2] if shown else ''
        request = self.status_of_tracker.begin_request()
        self.init_pub.publish(msg)
        self.get_logger().info(f'target sent: [{x:.0f}, {y:.0f}, {w:.0f}, {h:.0f}] on the frame of '
                               f'{stamp[0]}.{stamp[1]:09d}')
        return request

    def request_stop(self):
        if not self.stop_client.service_is_ready():
            raise Unavailable(f'{self._tracker}/stop is not offered: is {self._tracker} running?')
        self.get_logger().info('stop requested')
        return self.stop_client.call_async(Trigger.Request())

    def send_manual(self, push: Tuple[float, float, float]) -> None:
        self.head.send_manual(push)

    def send_centre(self, point: Tuple[float, float], stamp: Stamp) -> None:
        shown = self._find_shown(stamp)
        self.head.send_centre(point, stamp, shown[2] if shown else '')
        self.get_logger().info(f'centre on ({point[0]:.0f}, {point[1]:.0f}) of the frame of '
                               f'{stamp[0]}.{stamp[1]:09d}')

    def release_manual(self) -> None:
        self.head.release()

    def destroy_node(self) -> None:
        self.server.stop()
        self.head.release()
        super().destroy_node()


def _stamp(header) -> Stamp:
    return header.stamp.sec, header.stamp.nanosec


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of `ros2 run siamtpn_ros operator_console`."""
    argv = sys.argv if args is None else args
    if '--help' in argv or '-h' in argv:
        print('usage: operator_console [--ros-args -r image:=/camera/image_raw [-p port:=8080] '
              '[-p host:=0.0.0.0 -p token:=SECRET] [-p tracker:=tracker_node]]')
        print(__doc__)
        print('parameters: ' + ', '.join(f'{k} ({v[0]!r}: {v[1]})' for k, v in DEFAULTS.items()))
        return 0
    return run_node('operator_console', argv, OperatorConsole)


if __name__ == '__main__':
    sys.exit(main())
