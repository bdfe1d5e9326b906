"""What the console's tests share: the scene by frame stamp, the console's page and API as clients use them.

The simulator's ground truth and the tracker's output by frame stamp, the address the console logs, its
page in headless Chromium, and its HTTP and WebSocket API.
"""
import http.client
import json
import re
import time
from typing import Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from vision_msgs.msg import Detection2D

import launch_helpers
from browser_harness import drag_box
from ros_harness import Client
from siamtpn_core.evaluation.metrics import iou
from siamtpn_ros.bags.bag_io import detection_box

TOKEN = 'console-test-token'
RELIABLE = QoSProfile(depth=500, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
Stamp = Tuple[int, int]


class Scene(Client):
    """The simulator's ground truth and what the tracker publishes, by frame stamp."""

    def __init__(self) -> None:
        super().__init__('console_test')
        self.truth: Dict[Stamp, Optional[List[float]]] = {}
        self.frames: List[Stamp] = []
        self.detections: List[Detection2D] = []
        self.states: List[str] = []
        self.timings = 0
        subscribe = self.node.create_subscription
        subscribe(Detection2D, '/groundtruth', self._on_truth, RELIABLE)
        subscribe(Detection2D, '/tracker_node/detection', self.detections.append, RELIABLE)
        subscribe(String, '/tracker_node/state', lambda m: self.states.append(m.data), LATCHED)
        subscribe(DiagnosticArray, '/tracker_node/timing', self._on_timing, RELIABLE)

    def _on_timing(self, msg: DiagnosticArray) -> None:
        self.timings += 1

    def _on_truth(self, msg: Detection2D) -> None:
        stamp = stamp_of(msg)
        self.frames.append(stamp)
        self.truth[stamp] = detection_box(msg) if msg.results and msg.bbox.size_x > 0 else None

    def truth_at(self, stamp: Stamp, timeout: float = 10.0) -> Optional[List[float]]:
        assert self.has_truth(stamp, timeout), f'no ground truth for frame {stamp}'
        return self.truth[stamp]

    def has_truth(self, stamp: Stamp, timeout: float) -> bool:
        return self.spin_until(lambda: stamp in self.truth, timeout)

    def tracked_on_target(self, since: Stamp, within_frames: int, timeout: float = 180.0) -> Detection2D:
        """Return the first detection after frame `since` on the true box (IoU >= 0.5), `within_frames`."""
        def found() -> Optional[Detection2D]:
            for detection in self.detections:
                stamp = stamp_of(detection)
                if stamp >= since and self.truth.get(stamp) is not None and \
                        box_iou(detection_box(detection), self.truth[stamp]) >= 0.5:
                    return detection
            return None

        def decided() -> bool:
            return found() is not None or self.frames_after(since) > within_frames
        assert self.spin_until(decided, timeout), f'the simulator did not get {within_frames} frames further'
        detection = found()
        assert detection is not None and self.frames_after(since, stamp_of(detection)) <= within_frames, (
            f'no detection on the target within {within_frames} frames: '
            f'{[(stamp_of(d), detection_box(d), self.truth.get(stamp_of(d))) for d in self.detections[-3:]]}')
        return detection

    def frames_after(self, since: Stamp, until: Optional[Stamp] = None) -> int:
        return sum(1 for s in self.frames if since < s and (until is None or s <= until))

    def wait_for_tracker(self, timeout: float = 120.0) -> None:
        """Wait until the tracker has taken frames (it answers each on ~/timing) and is IDLE.

        Also until ground truth flows: each topic is matched on its own, and a frame the console
        shows before /groundtruth is matched never gets a true box here.
        """
        assert self.spin_until(lambda: self.timings >= 5, timeout), 'tracker_node processes no frames'
        assert self.spin_until(lambda: len(self.frames) >= 5, timeout), 'the simulator sends no ground truth'
        self.wait_for_state('IDLE')

    def wait_for_state(self, state: str, timeout: float = 60.0) -> None:
        assert self.spin_until(lambda: self.states and self.states[-1] == state, timeout), self.states[-5:]


def stamp_of(msg) -> Stamp:
    return msg.header.stamp.sec, msg.header.stamp.nanosec


def box_iou(a, b) -> float:
    return float(iou([a], [b])[0])


def console_address(launched: launch_helpers.LaunchedNode, timeout: float = 60.0) -> Tuple[str, int]:
    """Return (host, port) the console logged it serves on."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        match = re.search(r'operator console for \S+ at http://([\d.]+):(\d+)/', launched.output())
        if match:
            return match.group(1), int(match.group(2))
        time.sleep(0.2)
    raise AssertionError(f'the console never said where it serves:\n{launched.output()[-2000:]}')


# --- the browser ---------------------------------------------------------------------------------------
def view_frames(driver) -> int:
    return int(driver.find_element('id', 'view').get_attribute('data-frames') or 0)


def wait_page(driver, condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f'{what} (page: {driver.find_element("id", "message").text!r})'
        time.sleep(0.1)


def drag_on_target(driver, scene: Scene) -> Tuple[Stamp, List[float], List[float]]:
    """Drag the true box of the frame the page shows; return the stamp and box the page sent, and the drag.

    The page freezes on the frame shown at the press and sends that frame's stamp: usually the frame
    read here, one later when a frame arrives between this read and the press. A frame whose truth has not
    reached this test (a loaded machine) is passed over for the next one, as is a frame without the target.
    """
    view = driver.find_element('id', 'view')
    box, known = None, 0
    for _ in range(50):
        shown = (int(view.get_attribute('data-stamp-sec')), int(view.get_attribute('data-stamp-nanosec')))
        if scene.has_truth(shown, 2.0):
            known += 1
            box = scene.truth[shown]
            if box is not None:
                break
        time.sleep(0.2)
    assert known, 'no frame the page showed has a ground truth here'
    assert box is not None, 'the target never came into view'
    drag_box(driver, view, box)
    wait_page(driver, lambda: view.get_attribute('data-sent-stamp'), 10, 'the page sent no target')
    sec, nanosec = view.get_attribute('data-sent-stamp').split('.')
    sent_stamp = (int(sec), int(nanosec))
    assert sent_stamp >= shown, (sent_stamp, shown)
    message = driver.find_element('id', 'message')
    wait_page(driver, lambda: not message.text.startswith('setting the target'), 30,
              'the console never answered')
    assert 'taken' in message.text, (message.text, box)  # a refusal says why
    return sent_stamp, [float(v) for v in view.get_attribute('data-sent-box').split(',')], list(box)


# --- the API as a client uses it ---------------------------------------------------------------------------
def request(port: int, method: str, path: str, body: bytes = b'', headers: Optional[dict] = None,
            token: Optional[str] = TOKEN) -> Tuple[int, dict]:
    connection = http.client.HTTPConnection('127.0.0.1', port, timeout=30)
    headers = dict(headers or {})
    if token is not None:
        headers.setdefault('Authorization', f'Bearer {token}')
    try:
        connection.request(method, path, body=body, headers=headers)
        response = connection.getresponse()
        text = response.read().decode()
    finally:
        connection.close()
    try:
        return response.status, json.loads(text)
    except ValueError:
        return response.status, {'error': text}


def post(port: int, path: str, value, **options) -> Tuple[int, dict]:
    body = value if isinstance(value, bytes) else json.dumps(value).encode()
    headers = options.pop('headers', {'Content-Type': 'application/json'})
    return request(port, 'POST', path, body, headers, **options)


async def shown_frames(port: int, count: int, token: Optional[str] = TOKEN, with_jpeg: bool = False) -> list:
    """Open the view's WebSocket as the page does; return the descriptions of `count` frames.

    With `with_jpeg`, (description, JPEG bytes) pairs.
    """
    import aiohttp
    frames = []
    async with aiohttp.ClientSession() as session:
        params = {'token': token} if token else None
        async with session.ws_connect(f'http://127.0.0.1:{port}/ws', params=params,
                                      timeout=aiohttp.ClientWSTimeout(ws_close=5)) as ws:
            description = None
            async for message in ws:
                if message.type == aiohttp.WSMsgType.TEXT and json.loads(message.data)['type'] == 'frame':
                    description = json.loads(message.data)
                elif message.type == aiohttp.WSMsgType.BINARY and description is not None:
                    frames.append((description, message.data) if with_jpeg else description)
                    description = None
                    if len(frames) >= count:
                        break
    return frames
