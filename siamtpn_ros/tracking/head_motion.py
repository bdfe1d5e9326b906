"""The PTZ head's pose and the camera's intrinsics at a frame's stamp, for ego-motion (no ROS here).

Joint states and camera infos arrive on their own topics at their own rates; each frame asks for the
view in force at its stamp: the head angles interpolated between the two nearest joint samples, the
intrinsics of the nearest camera info. A frame often arrives before the joint state of its own stamp
(a camera driver publishes the image first): `wait_for_joints` lets the frame wait a few milliseconds
for it, since the view of the sample before is one frame's rotation short, and the next frame's
correction then twice as large.
"""
import bisect
import math
import threading
import time
from collections import deque
from typing import Deque, List, Optional, Tuple

from siamtpn_core.robust import CameraView

MAX_GAP_S = 0.25  # a frame farther than this from every joint sample gets no view


class HeadMotionBuffer:
    """Recent (stamp, pan, tilt) samples and (stamp, fx, fy, cx, cy) intrinsics.

    Thread-safe: the node's subscriptions push while its inference thread asks for views.
    """

    def __init__(self, horizon: int = 200) -> None:
        self._joints: Deque[Tuple[float, float, float]] = deque(maxlen=horizon)
        self._intrinsics: Deque[Tuple[float, float, float, float, float]] = deque(maxlen=horizon)
        self._lock = threading.Lock()
        self._joint_arrived = threading.Condition(self._lock)

    def push_joints(self, stamp_s: float, pan: float, tilt: float) -> None:
        """Add a head pose; samples out of order are dropped."""
        with self._lock:
            if not self._joints or stamp_s > self._joints[-1][0]:
                self._joints.append((stamp_s, pan, tilt))
                self._joint_arrived.notify_all()

    def push_intrinsics(self, stamp_s: float, fx: float, fy: float, cx: float, cy: float) -> None:
        """Add a camera's intrinsics (fx changes with zoom); non-positive focal lengths are ignored."""
        with self._lock:
            if fx > 0 and fy > 0 and (not self._intrinsics or stamp_s > self._intrinsics[-1][0]):
                self._intrinsics.append((stamp_s, fx, fy, cx, cy))

    def wait_for_joints(self, stamp_s: float, timeout_s: float) -> bool:
        """Wait (at most `timeout_s`) for a joint sample at or after `stamp_s`; True once there is one.

        Returns at once when no joint states are coming (none yet, or the last one is MAX_GAP_S older
        than the frame): a frame never waits for a stream that is not there.
        """
        deadline = time.monotonic() + timeout_s
        with self._joint_arrived:
            while True:
                if self._joints and self._joints[-1][0] >= stamp_s:
                    return True
                remaining = deadline - time.monotonic()
                if remaining <= 0 or not self._joints or stamp_s - self._joints[-1][0] > MAX_GAP_S:
                    return False
                self._joint_arrived.wait(remaining)

    def view_at(self, stamp_s: float) -> Optional[CameraView]:
        """Return the view at `stamp_s`, or None when no joint sample or intrinsics are near enough."""
        with self._lock:
            joints, intrinsics = list(self._joints), list(self._intrinsics)
        pose = _pose_at(joints, stamp_s)
        if pose is None or not intrinsics:
            return None
        _, fx, fy, cx, cy = min(intrinsics, key=lambda sample: abs(sample[0] - stamp_s))
        return CameraView(pose[0], pose[1], fx, fy, cx, cy)


def _pose_at(joints: List[Tuple[float, float, float]], stamp_s: float) -> Optional[Tuple[float, float]]:
    """Head angles at `stamp_s`: interpolated between the two samples around it, else the nearest."""
    if not joints:
        return None
    stamps = [sample[0] for sample in joints]
    i = bisect.bisect_left(stamps, stamp_s)
    if 0 < i < len(stamps):
        (t0, pan0, tilt0), (t1, pan1, tilt1) = joints[i - 1], joints[i]
        if t1 - t0 <= 2 * MAX_GAP_S:
            a = (stamp_s - t0) / (t1 - t0)
            return pan0 + a * math.remainder(pan1 - pan0, 2 * math.pi), tilt0 + a * (tilt1 - tilt0)
    nearest = min((joints[j] for j in (i - 1, i) if 0 <= j < len(stamps)),
                  key=lambda sample: abs(sample[0] - stamp_s))
    if abs(nearest[0] - stamp_s) <= MAX_GAP_S:
        return nearest[1], nearest[2]
    return None
