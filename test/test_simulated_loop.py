"""The scripted scene events and the PTZ loop run in one process."""
import math

import pytest

from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.robust import RobustTracker
from siamtpn_core.tracker import TrackState
from siamtpn_ros.ptz.ptz_scene import HeadState, parse_events, PtzWorld, scripted_pan_rate, SceneEvent
from siamtpn_ros.ptz.simulated_loop import loop_metrics, reacquire_time, run_loop


def test_events_are_read_from_text_and_bad_ones_refused_with_the_format() -> None:
    events = parse_events('occlusion@8+2, exit@14+3,slew@20+0.5:-1.5')
    assert events == [SceneEvent('occlusion', 8.0, 2.0), SceneEvent('exit', 14.0, 3.0, 1.2),
                      SceneEvent('slew', 20.0, 0.5, -1.5)]
    assert parse_events('') == []
    for bad in ('occlusion@8', 'teleport@1+1', 'exit@1+0', 'slew@x+1'):
        with pytest.raises(ValueError, match='kind@start\\+duration|kind must be'):
            parse_events(bad)
    assert scripted_pan_rate(events, 20.2) == -1.5 and scripted_pan_rate(events, 20.6) is None


def test_an_occlusion_hides_the_target_and_an_exit_takes_it_out_of_view() -> None:
    events = [SceneEvent('occlusion', 1.0, 1.0), SceneEvent('exit', 3.0, 1.0, 1.2)]
    world = PtzWorld(seed=3, distractors=0, events=events)
    plain = PtzWorld(seed=3, distractors=0)
    azimuth, elevation, _ = world.target_direction(0.0)
    head = HeadState(pan=azimuth, tilt=-elevation)
    assert world.render(head, 0.5).visible
    assert world.render(head, 0.5).box_xywh == plain.render(head, 0.5).box_xywh
    assert not world.render(head, 1.5).visible and plain.render(head, 1.5).visible
    assert not world.render(head, 3.5).visible
    assert world.target_direction(3.5)[0] == pytest.approx(plain.target_direction(3.5)[0] + 1.2)
    assert world.render(head, 4.5).box_xywh == plain.render(head, 4.5).box_xywh


def test_the_robust_loop_holds_through_an_occlusion_and_takes_the_target_back() -> None:
    tracker = RobustTracker.from_checkpoint(str(DEFAULT_MODEL))
    occlusion = SceneEvent('occlusion', 1.0, 1.0)
    run = run_loop(tracker, seed=3, seconds=4.0, events=[occlusion], distractors=0, target_speed=0.5)
    during = [f for f in run.frames if occlusion.active(f.t)]
    assert not any(f.published for f in during[5:])  # the hidden target is not reported
    assert any(f.state is not TrackState.TRACKING for f in during)
    assert reacquire_time(run, occlusion) < 1.0
    metrics = loop_metrics(run)
    assert metrics['frames'] == len(run.frames) == 59 and metrics['visible_frames'] < 59
    assert metrics['distractor_switches'] == 0 and math.isfinite(metrics['mean_iou'])
    assert metrics['tracking_while_off'] < 0.2
