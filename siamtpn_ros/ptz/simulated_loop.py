"""The PTZ loop in one process, frame by frame: world, head, tracker and control law, without DDS.

A seed gives the same run every time, so that tracker modes compare fairly.

The tracker sees each frame as soon as it is rendered and the controller acts on it at once (no
transport or inference latency); what the loop measures is the tracker's and the law's behaviour,
not the system's timing, which the DDS runs (closed_loop) cover.
"""
import math
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from siamtpn_core.evaluation.metrics import pair_iou as iou
from siamtpn_core.robust import CameraView, RobustTracker
from siamtpn_core.robust.decision import Decision
from siamtpn_core.tracker import Tracker, TrackState
from .ptz_control import AxisGains, joint_velocities, PtzLaw, ZoomGains
from .ptz_scene import CameraModel, HeadLimits, HeadState, PtzHead, PtzWorld, scripted_pan_rate, SceneEvent
from .video_world import VideoWorld

Box = Tuple[float, float, float, float]


@dataclass
class LoopFrame:
    """One frame of a run."""

    t: float
    truth: Box
    visible: bool
    box: Box
    state: TrackState
    published: bool
    look_alikes: Tuple[Box, ...]
    offset: Tuple[float, float]  # the true target's centre from the image centre, fractions of the sides
    decision: Optional[Decision] = None  # what a robust tracker weighed this frame


@dataclass
class LoopRun:
    """A whole run and the scripted events it had."""

    frames: List[LoopFrame] = field(default_factory=list)
    events: Tuple[SceneEvent, ...] = ()


def standard_events(seed: int) -> Tuple[SceneEvent, ...]:
    """One occlusion, one exit and one jerk of the head per 30 s run.

    The jerk turns the head at its full rate (1.5 rad/s) for 0.25 s and straight back (21 degrees
    out and back in half a second, as a vehicle's yaw might), the direction set by the seed.
    """
    direction = 1.0 if seed % 2 == 0 else -1.0
    return (SceneEvent('occlusion', 6.0, 1.5), SceneEvent('exit', 12.0, 3.0, 1.2),
            SceneEvent('slew', 21.0, 0.25, 1.5 * direction),
            SceneEvent('slew', 21.25, 0.25, -1.5 * direction))


def run_loop(tracker: Tracker, seed: int, seconds: float = 30.0, rate_hz: float = 15.0,
             events: Sequence[SceneEvent] = (), distractors: int = 3, target_speed: float = 1.5,
             axis: AxisGains = AxisGains(kp=4.0), zoom: ZoomGains = ZoomGains(),
             command_timeout_s: float = 0.5,
             world: Optional[Union[PtzWorld, VideoWorld]] = None) -> LoopRun:
    """Run the loop; the tracker starts on the true box of the first frame.

    `world` replaces the procedural world of `seed` (a VideoWorld: the digital PTZ over a recording).
    """
    camera = world.camera if world is not None else CameraModel()
    if world is None:
        world = PtzWorld(seed, camera, target_speed=target_speed, distractors=distractors, events=events)
    azimuth, elevation, _ = world.target_direction(0.0)
    head = world.make_head(HeadLimits(), HeadState(pan=azimuth, tilt=-elevation))
    law = PtzLaw(axis, zoom, 1.0 / rate_hz)
    dt = 1.0 / rate_hz
    first = world.render(head.state, 0.0)
    tracker.init(first.image, first.box_xywh)
    previous_view = _view(camera, head.state)
    run = LoopRun(events=tuple(events))
    last_detection = 0.0
    for index in range(1, int(seconds * rate_hz)):
        t = index * dt
        if world.ended(t):
            break
        slew = scripted_pan_rate(events, t)
        if slew is not None:
            head.set_command(slew, 0.0, 0.0)
        head.step(dt)
        rendered = world.render(head.state, t)
        view = _view(camera, head.state)
        result = _track(tracker, rendered.image, (previous_view, view))
        previous_view = view
        published = result.state is TrackState.TRACKING and (
            isinstance(tracker, RobustTracker) or result.score >= tracker.config.score_threshold)
        if slew is None:
            last_detection = _control(law, head, camera, result.box_xywh, published, t, last_detection,
                                      holds=isinstance(tracker, RobustTracker) and result.state is not
                                      TrackState.TRACKING, timeout_s=command_timeout_s)
        run.frames.append(LoopFrame(t, rendered.box_xywh, rendered.visible, result.box_xywh, result.state,
                                    published, rendered.look_alikes, _offset(rendered, camera),
                                    getattr(tracker, 'last_decision', None)))
    return run


def _view(camera: CameraModel, state: HeadState) -> CameraView:
    return CameraView(state.pan, state.tilt, *camera.intrinsics(state.zoom))


def _track(tracker: Tracker, image: np.ndarray, motion):
    if isinstance(tracker, RobustTracker):
        return tracker.track(image, camera_motion=motion)
    return tracker.track(image)


def _control(law: PtzLaw, head: PtzHead, camera: CameraModel, box: Box, published: bool, t: float,
             last_detection: float, holds: bool, timeout_s: float) -> float:
    """One controller tick as ptz_controller_node makes it; returns the time of the last detection."""
    intrinsics = (*camera.intrinsics(head.state.zoom), camera.width, camera.height)
    law.observe_head(t, -head.state.pan, head.state.tilt)  # the joint states (head_pose_in_law_frame's signs)
    if published:
        pan, tilt, zoom = law.step(box, 0.0, t, t, intrinsics)
        head.set_command(*joint_velocities(pan, tilt, 1.0, 1.0), zoom)  # the node's default signs
        return t
    if holds or t - last_detection > timeout_s:  # the state says hold, or the detections stopped
        head.set_command(0.0, 0.0, 0.0)
        law.reset()
    return last_detection


def _offset(rendered, camera: CameraModel) -> Tuple[float, float]:
    if not rendered.visible:
        return math.nan, math.nan
    x, y, w, h = rendered.box_xywh
    return (x + w / 2 - camera.width / 2) / camera.width, (y + h / 2 - camera.height / 2) / camera.height


def loop_metrics(run: LoopRun, rate_hz: float = 15.0) -> dict:
    """Distractor switches, frames lost, re-acquisition times, IoU, centring and state trust of a run."""
    visible = [f for f in run.frames if f.visible]
    on_target = [f.published and iou(f.box, f.truth) >= 0.1 for f in visible]
    switched = [f.published and iou(f.box, f.truth) < 0.1 and any(iou(f.box, d) > 0.3 for d in f.look_alikes)
                for f in run.frames]
    switches = sum(1 for a, b in zip([False] + switched, switched) if b and not a)
    tracking = [f for f in run.frames if f.state is TrackState.TRACKING]
    lost = [f for f in run.frames if f.state is TrackState.LOST]
    offsets = np.array([f.offset for f in visible]).reshape(-1, 2)
    return {
        'frames': len(run.frames), 'visible_frames': len(visible),
        'distractor_switches': switches,
        'frames_lost': int(len(visible) - sum(on_target)),
        'reacquire_s': {e.kind: reacquire_time(run, e) for e in run.events},
        'mean_iou': float(np.mean([iou(f.box, f.truth) for f in visible])) if visible else math.nan,
        'rms_centring': float(np.sqrt(np.mean(np.sum(offsets ** 2, axis=1)))) if len(offsets) else math.nan,
        # The truth is the target's part inside the frame (zeros when none is).
        'tracking_while_off': _share(tracking, lambda f: iou(f.box, f.truth) == 0.0),
        'lost_while_on': _share(lost, lambda f: f.visible and iou(f.box, f.truth) >= 0.3),
    }


def reacquire_time(run: LoopRun, event: SceneEvent) -> float:
    """Seconds from the end of an event to the first published box on the target (inf: never)."""
    end = event.start_s + event.duration_s
    for frame in run.frames:
        if frame.t >= end and frame.visible and frame.published and iou(frame.box, frame.truth) >= 0.3:
            return frame.t - end
    return math.inf


def _share(frames: list, predicate) -> Optional[float]:
    return sum(map(predicate, frames)) / len(frames) if frames else None
