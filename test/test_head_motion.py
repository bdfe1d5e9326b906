"""The head's view at a frame's stamp (ego-motion input) and the heap trimmer of the tracker node."""
import math
import sys
import threading
import time

import pytest

from siamtpn_ros.common.allocator import HeapTrimmer
from siamtpn_ros.tracking.head_motion import HeadMotionBuffer, MAX_GAP_S


def buffer_with_intrinsics() -> HeadMotionBuffer:
    """Return a buffer with one camera info (fx 500 at t=0, 600 at t=1)."""
    head = HeadMotionBuffer()
    head.push_intrinsics(0.0, 500.0, 500.0, 320.0, 180.0)
    head.push_intrinsics(1.0, 600.0, 600.0, 320.0, 180.0)
    return head


def test_the_pose_is_interpolated_between_the_two_nearest_joint_samples() -> None:
    head = buffer_with_intrinsics()
    head.push_joints(0.0, 0.1, 0.2)
    head.push_joints(0.1, 0.3, 0.0)
    view = head.view_at(0.025)
    assert (view.pan, view.tilt) == pytest.approx((0.15, 0.15))
    assert view.fx == 500.0 and (view.cx, view.cy) == (320.0, 180.0)
    head.push_joints(0.95, 0.3, 0.0)
    assert head.view_at(0.9).fx == 600.0  # the nearest camera info


def test_pan_interpolates_the_short_way_across_the_wrap_at_pi() -> None:
    head = buffer_with_intrinsics()
    head.push_joints(0.0, math.pi - 0.05, 0.0)
    head.push_joints(0.1, -math.pi + 0.05, 0.0)
    pan = head.view_at(0.05).pan
    assert math.remainder(pan - math.pi, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_no_view_without_joints_or_intrinsics_or_far_from_every_sample() -> None:
    head = HeadMotionBuffer()
    head.push_joints(0.0, 0.1, 0.0)
    assert head.view_at(0.0) is None  # no camera info yet
    head = buffer_with_intrinsics()
    assert head.view_at(0.0) is None  # no joint state yet
    head.push_joints(1.0, 0.1, 0.0)
    assert head.view_at(1.0 + MAX_GAP_S / 2).pan == 0.1
    assert head.view_at(1.0 + 2 * MAX_GAP_S) is None
    head.push_joints(0.5, 0.9, 0.0)  # out of order: dropped
    assert head.view_at(0.5) is None


def test_non_positive_focal_lengths_are_ignored() -> None:
    head = HeadMotionBuffer()
    head.push_intrinsics(0.0, 0.0, 0.0, 0.0, 0.0)  # an uncalibrated camera's CameraInfo
    head.push_joints(0.0, 0.0, 0.0)
    assert head.view_at(0.0) is None


def test_the_heap_is_trimmed_at_most_once_an_interval() -> None:
    trimmer = HeapTrimmer(interval_s=3600.0)
    assert trimmer.available  # glibc on this machine
    assert not trimmer.maybe_trim()
    trimmer.interval_s = 0.0
    assert trimmer.maybe_trim() and trimmer.maybe_trim()


def test_views_can_be_asked_for_while_samples_arrive_on_another_thread() -> None:
    head = HeadMotionBuffer(horizon=50)
    errors = []

    def push() -> None:
        for i in range(60000):
            head.push_joints(i * 0.01, 0.001 * i, 0.0)
            head.push_intrinsics(i * 0.01, 500.0, 500.0, 320.0, 180.0)

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as the node's tiny interval and more
    pusher = threading.Thread(target=push)
    pusher.start()
    try:
        while pusher.is_alive():
            head.view_at(100.0)
    except RuntimeError as exc:  # 'deque mutated during iteration' without the buffer's lock
        errors.append(exc)
    finally:
        pusher.join()
        sys.setswitchinterval(interval)
    assert not errors


def test_a_frame_waits_for_the_joint_state_of_its_own_stamp_that_arrives_after_it() -> None:
    head = buffer_with_intrinsics()
    head.push_joints(0.0, 0.0, 0.0)
    late = threading.Timer(0.01, head.push_joints, (0.1, 0.05, 0.0))  # the frame's own pose, 10 ms late
    late.start()
    started = time.monotonic()
    assert head.wait_for_joints(0.1, timeout_s=5.0)
    assert time.monotonic() - started < 2.5  # returned when the sample came, not at the timeout
    assert head.view_at(0.1).pan == pytest.approx(0.05)  # not the sample before: a frame's rotation short
    late.join()


def test_no_wait_without_a_live_joint_stream_and_a_bounded_wait_with_one() -> None:
    head = buffer_with_intrinsics()
    started = time.monotonic()
    assert not head.wait_for_joints(1.0, timeout_s=5.0)  # no joint states at all
    head.push_joints(0.0, 0.0, 0.0)
    assert not head.wait_for_joints(0.0 + 2 * MAX_GAP_S, timeout_s=5.0)  # the stream stopped long ago
    assert time.monotonic() - started < 2.5  # neither waited for its timeout
    waited = time.monotonic()
    assert not head.wait_for_joints(0.1, timeout_s=0.05)  # live, but the sample never comes: 50 ms
    assert 0.05 <= time.monotonic() - waited < 2.5
    assert head.wait_for_joints(0.0, timeout_s=1.0)  # already there
