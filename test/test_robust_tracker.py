"""The robust tracker mode: each mechanism on constructed cases, and the tracker on scripted scenes."""
import math
from dataclasses import replace

import numpy as np
import pytest

from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.robust import RobustConfig, RobustTracker, TRACKER_MODES, transfer_box
from siamtpn_core.robust.candidates import appearance, peak_indices, similarity
from siamtpn_core.robust.motion import BoxMotion
from siamtpn_core.robust.quality import FrameEvidence, QualitySettings, TrackQuality
from siamtpn_core.robust.redetection import RedetectionSchedule, tile_centres
from siamtpn_core.robust.tint import mean_colour, tint_likeness
from siamtpn_core.robust.tracker import shape_change_penalty
from siamtpn_core.synthetic import paste_sprite, random_sprite
from siamtpn_core.tracker import Tracker, TrackState
from siamtpn_ros.ptz.ptz_scene import HeadState, PtzWorld
from siamtpn_ros.ptz.simulated_loop import iou, run_loop
from siamtpn_ros.ptz.switch_audit import find_switches
from robust_scenes import centre, look_alike_after_the_target, look_alike_beside_then_in_place, scene, view


@pytest.fixture(scope='module')
def robust() -> RobustTracker:
    """The default model in robust mode (torch, one thread)."""
    return RobustTracker.from_checkpoint(str(DEFAULT_MODEL))


# --- ego-motion ----------------------------------------------------------------------------------
def test_a_pan_moves_the_centre_by_the_focal_length_times_the_tangent() -> None:
    before, after = view(pan=0.0), view(pan=0.1)  # turning left: the scene moves right
    fx, cx, cy = before.fx, before.cx, before.cy
    moved = transfer_box((cx - 10, cy - 10, 20, 20), before, after)
    assert centre(moved) == pytest.approx((cx + fx * math.tan(0.1), cy), abs=1e-6)
    assert moved[2:] == pytest.approx((20, 20))


def test_a_tilt_down_moves_the_scene_up_and_a_zoom_scales_about_the_centre() -> None:
    before = view()
    tilted = transfer_box((before.cx - 5, before.cy - 5, 10, 10), before, view(tilt=0.05))
    assert centre(tilted)[1] == pytest.approx(before.cy - before.fy * math.tan(0.05), abs=1e-6)
    zoomed = transfer_box((before.cx + 40, before.cy - 10, 20, 10), before, view(zoom=2.0))
    assert centre(zoomed) == pytest.approx((before.cx + 100, before.cy - 10), abs=1e-6)
    assert zoomed[2:] == pytest.approx((40, 20))


def test_the_transfer_agrees_with_the_simulator_for_a_slew_with_tilt_and_zoom() -> None:
    world = PtzWorld(seed=1, distractors=0)
    a, b = HeadState(pan=0.3, tilt=0.1, zoom=1.5), HeadState(pan=0.42, tilt=0.02, zoom=2.1)
    for azimuth, elevation in ((0.35, -0.05), (0.2, -0.15), (0.5, 0.02)):
        u0, v0 = world.project(a, azimuth, elevation)
        u1, v1 = world.project(b, azimuth, elevation)
        moved = transfer_box((u0 - 1, v0 - 1, 2, 2), view(a.pan, a.tilt, a.zoom), view(b.pan, b.tilt, b.zoom))
        assert centre(moved) == pytest.approx((u1, v1), abs=1e-6)


# --- motion, peaks, state, tiles ---------------------------------------------------------------
def test_the_motion_filter_learns_a_constant_velocity() -> None:
    motion = BoxMotion((100, 100, 40, 40))
    for frame in range(1, 15):
        motion.predict()
        motion.update((100 + 6 * frame, 100 - 3 * frame, 40, 40), 1.0, 0.5)
    predicted = motion.predict()
    assert centre(predicted) == pytest.approx((120 + 6 * 15, 120 - 3 * 15), abs=1.5)


def test_peaks_are_distinct_local_maxima_best_first() -> None:
    yy, xx = np.mgrid[0:20, 0:20]

    def bump(x: int, y: int, width: float) -> np.ndarray:
        return np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / width)
    ranked = (bump(5, 6, 4.0) + 0.8 * bump(15, 12, 4.0) + 0.1 * bump(2, 17, 2.0)).reshape(-1)
    assert peak_indices(ranked, 20, 3, min_ratio=0.3) == [6 * 20 + 5, 12 * 20 + 15]
    assert peak_indices(ranked, 20, 3, min_ratio=0.05) == [6 * 20 + 5, 12 * 20 + 15, 17 * 20 + 2]
    assert peak_indices(ranked, 20, 1, min_ratio=0.0) == [6 * 20 + 5]


def test_colour_signatures_tell_a_recoloured_look_alike_from_the_target() -> None:
    rng = np.random.default_rng(3)
    sprite = random_sprite(rng)
    look_alike = sprite.recoloured(rng, 0.3)
    frame = np.full((200, 400, 3), 90, np.uint8)
    a = paste_sprite(frame, sprite, (100, 100), 80)
    b = paste_sprite(frame, look_alike, (300, 100), 80)
    again = np.full((200, 400, 3), 90, np.uint8)
    c = paste_sprite(again, sprite, (250, 90), 70)
    own = appearance(frame, a)
    assert similarity(own, appearance(again, c)) > 0.8
    assert similarity(own, appearance(frame, b)) < similarity(own, appearance(again, c)) - 0.2
    assert similarity(own, appearance(frame, (390, 190, 1, 1))) == 0.0  # nothing inside: no signature


def test_the_mean_colour_tells_a_slightly_recoloured_look_alike_that_the_histogram_passes() -> None:
    rng = np.random.default_rng(3)
    sprite = random_sprite(rng)
    look_alike = sprite.recoloured(rng, 0.08)  # every channel shifted by up to 20 levels
    frame = np.full((200, 400, 3), 90, np.uint8)
    a = paste_sprite(frame, sprite, (100, 100), 80)
    b = paste_sprite(frame, look_alike, (300, 100), 80)
    again = np.full((200, 400, 3), 90, np.uint8)
    c = paste_sprite(again, sprite, (250, 90), 70)
    assert similarity(appearance(frame, a), appearance(frame, b)) > 0.9  # the same bins, nearly
    own = mean_colour(frame, a)
    assert tint_likeness(own, mean_colour(again, c)) > 0.95
    assert tint_likeness(own, mean_colour(frame, b)) < 0.7
    assert mean_colour(frame, (390, 190, 1, 1)) is None and tint_likeness(own, None) == 0.0


def test_a_change_of_light_moves_the_targets_mean_chroma_less_than_a_recolouring_does() -> None:
    """The whole scene 20 % darker or brighter (shade, exposure) leaves the target's mean chroma closer to
    its own than a look-alike shifted by up to 20 levels per channel comes (the test above: < 0.7)."""
    rng = np.random.default_rng(3)
    frame = np.full((200, 400, 3), 90, np.uint8)
    box = paste_sprite(frame, random_sprite(rng), (100, 100), 80)
    own = mean_colour(frame, box)
    for gain in (0.8, 1.2):
        lit = np.clip(frame.astype(np.float32) * gain, 0, 255).astype(np.uint8)
        assert tint_likeness(own, mean_colour(lit, box)) > 0.72


def test_the_size_penalty_spares_an_unchanged_box_and_grows_with_the_change() -> None:
    # ltrb per point: the same 0.2 x 0.1 box, one twice as large, one of the other aspect ratio.
    same, double, turned = [0.1, 0.05, 0.1, 0.05], [0.2, 0.1, 0.2, 0.1], [0.05, 0.1, 0.05, 0.1]
    penalty = shape_change_penalty(np.array([same, double, turned]), 0.2, 0.1, k=0.15)
    assert penalty[0] == pytest.approx(1.0)
    assert 0 < penalty[1] < 1 and 0 < penalty[2] < 1
    assert penalty[1] == pytest.approx(math.exp(-0.15))  # size ratio 2, aspect unchanged: exp(-k (2 - 1))
    assert penalty[2] < penalty[1]  # aspect ratio 0.25 against 1 (size equal): a larger change
    assert shape_change_penalty(np.array([double]), 0.2, 0.1, k=0.0)[0] == 1.0


def test_the_state_needs_several_frames_to_turn_lost_and_distrusts_jumps_and_rivals() -> None:
    settings = QualitySettings(track_score=0.3, lost_score=0.15, lost_after_frames=3)
    quality = TrackQuality()
    good = FrameEvidence(score=0.9, jump=0.1, ambiguous=False, looks_right=True)
    weak = FrameEvidence(score=0.05, jump=0.1, ambiguous=False, looks_right=True)
    assert quality.update(good, settings) is TrackState.TRACKING
    assert [quality.update(weak, settings) for _ in range(3)] == [TrackState.UNCERTAIN, TrackState.UNCERTAIN,
                                                                  TrackState.LOST]
    quality.reset()
    assert quality.update(FrameEvidence(0.9, 2.5, False, True), settings) is TrackState.UNCERTAIN
    assert quality.update(FrameEvidence(0.9, 0.1, True, True), settings) is TrackState.UNCERTAIN
    assert quality.update(FrameEvidence(0.9, 0.1, False, False), settings) is TrackState.UNCERTAIN
    assert quality.update(good, settings) is TrackState.TRACKING


def test_redetection_tiles_cover_the_frame_and_alternate_with_the_last_position() -> None:
    side = 5.0 * 30
    tiles = tile_centres(1280, 720, side)
    for x in range(0, 1280, 17):
        for y in range(0, 720, 17):
            assert any(abs(x - tx) <= side / 2 and abs(y - ty) <= side / 2 for tx, ty in tiles)
    schedule = RedetectionSchedule((600, 300, 30, 30), 1280, 720, 5.0)
    priors = [schedule.next_prior() for _ in range(2 * len(tiles))]
    assert priors[0::2] == [(600.0, 300.0, 30.0, 30.0)] * len(tiles)
    assert sorted(centre(p) for p in priors[1::2]) == sorted(tiles)
    assert schedule.frames_per_sweep == 2 * len(tiles)


# --- the tracker on scripted scenes ------------------------------------------------------------
def test_a_target_that_leaves_is_declared_lost_then_found_again_elsewhere(robust) -> None:
    def target_at(i):
        if i < 20:
            return 150 + 4 * i, 180
        if i < 40:
            return None  # out of sight
        return 500, 120  # comes back far from where it left
    frames, boxes = scene(90, target_at)
    robust.init(frames[0], boxes[0])
    states = [robust.track(frame) for frame in frames[1:]]
    assert all(r.state is TrackState.TRACKING for r in states[:18])
    gone = [r.state for r in states[20:39]]
    assert TrackState.LOST in gone and gone[-1] is TrackState.LOST
    back = [i for i, r in enumerate(states[39:], start=40) if r.recovered]
    assert back, 'the target was never re-acquired'
    assert states[back[0] - 2].state is TrackState.UNCERTAIN  # the match taken, not yet trusted
    assert iou(states[back[0] - 1].box_xywh, boxes[back[0]]) > 0.5
    assert all(iou(r.box_xywh, boxes[i]) > 0.5 for i, r in enumerate(states[back[0]:], start=back[0] + 1))
    assert back[0] - 40 <= RedetectionSchedule(boxes[19], 640, 360, 5.0).frames_per_sweep + 3


def test_a_crossing_look_alike_does_not_take_the_track(robust) -> None:
    frames, boxes = scene(60, lambda i: (140 + 6 * i, 180), lambda i: (500 - 6 * i, 176))

    def overlaps(tracker) -> list:
        tracker.init(frames[0], boxes[0])
        return [iou(tracker.track(frame).box_xywh, boxes[i]) for i, frame in enumerate(frames[1:], start=1)]
    assert min(overlaps(Tracker(robust.backend, robust.config, robust.network_config))) < 0.1  # it hops
    assert min(overlaps(robust)) > 0.3


def tracking_the_look_alike(robust: RobustTracker, settings: RobustConfig, frames, boxes, look_alike,
                            followed: int) -> int:
    """Track a scene with `settings`: the frames TRACKING on the look-alike.

    The target must be TRACKING, and tracked, on the `followed` frames after the first.
    """
    tracker = RobustTracker(robust.backend, robust.config, robust.network_config, settings)
    tracker.init(frames[0], boxes[0])
    results = [tracker.track(frame) for frame in frames[1:]]
    assert all(r.state is TrackState.TRACKING and iou(r.box_xywh, boxes[i]) > 0.5
               for i, r in enumerate(results[:followed], start=1))
    return sum(r.state is TrackState.TRACKING and look_alike[i] is not None
               and iou(r.box_xywh, look_alike[i]) > 0.3 for i, r in enumerate(results, start=1))


def test_a_look_alike_met_beside_the_target_is_not_taken_for_it_when_the_target_is_gone(robust) -> None:
    """The look-alike stands 1.6 sides away (remembered as a rival), then moves onto the spot where the
    target vanished: without the rival rule it is tracked with full confidence, with it never."""
    scene_ = look_alike_beside_then_in_place(recolour=0.35)
    without = RobustConfig(rival_margin=None, reacquire_rival_margin=None, own_slack=None, tint_slack=None)
    assert tracking_the_look_alike(robust, without, *scene_, followed=11) >= 10
    rule_alone = RobustConfig(own_slack=None, tint_slack=None)
    assert tracking_the_look_alike(robust, rule_alone, *scene_, followed=11) == 0


def test_a_look_alike_never_met_is_not_taken_for_the_target_when_less_like_it_than_it_stays(robust) -> None:
    """A look-alike of fairly close colours (above the fixed 0.5, never seen beside the target) comes
    into view where the target vanished: the target looked far more like itself while followed, so
    the look-alike is not taken for it; with the fixed threshold alone it is tracked."""
    scene_ = look_alike_after_the_target()
    assert tracking_the_look_alike(robust, RobustConfig(own_slack=None), *scene_, followed=32) >= 5
    assert tracking_the_look_alike(robust, RobustConfig(own_slack=0.1), *scene_, followed=32) == 0


def test_a_look_alike_of_nearly_the_targets_colours_is_not_taken_for_it_by_the_mean_colour_rule(
        robust) -> None:
    """A look-alike shifted by up to a tenth of full scale per channel, never seen beside the target, comes
    into view where the target vanished: its histogram passes the own-likeness bar and it is tracked; its
    mean chroma is further from the target's than the target's own strayed while followed, so with the
    rule it never is."""
    scene_ = look_alike_after_the_target(recolour=0.1, seed=7)
    assert tracking_the_look_alike(robust, RobustConfig(own_slack=0.1, tint_slack=None), *scene_,
                                   followed=32) >= 5
    assert tracking_the_look_alike(robust, RobustConfig(tint_slack=0.3), *scene_, followed=32) == 0


def test_before_a_30_frame_record_fills_a_look_alike_of_another_chroma_is_refused_by_a_5_frame_one(
        robust) -> None:
    """The target vanishes after 14 frames (under 1 s) and a look-alike shifted by up to a fifth of full
    scale per channel comes into view where it was: with a chroma record of 30 frames (the default until
    2026-12-24 night) it is tracked; the mean-chroma minimum (off by default) and the default 5-frame
    record refuse it."""
    scene_ = look_alike_after_the_target(count=40, followed=14, recolour=0.2, seed=7)
    late = RobustConfig(tint_record_frames=30)
    assert tracking_the_look_alike(robust, late, *scene_, followed=12) >= 5
    assert tracking_the_look_alike(robust, replace(late, tint_minimum=0.5), *scene_, followed=12) == 0
    assert tracking_the_look_alike(robust, RobustConfig(), *scene_, followed=12) == 0


def test_a_box_sliding_onto_a_look_alike_early_teaches_neither_the_look_nor_its_record(robust) -> None:
    """Loop seed 2044 (a tuning seed), 1.2 s in, the head still zooming: a look-alike of other chroma
    overlaps the target and the box slides onto it over half a second, each frame a little less like the
    target. If every trusted frame refreshes the remembered chroma and the bar waits for 30 frames, the
    tracker follows the look-alike away at 2.1 s. With the default (the record from 5 frames, and frames
    that stray below its floor less 0.2 refreshing neither the look nor the record) it declares the
    target LOST and finds it again by sweeping."""
    def run(settings: RobustConfig, seconds: float):
        tracker = RobustTracker(robust.backend, robust.config, robust.network_config, settings)
        return run_loop(tracker, 2044, seconds=seconds)
    every_frame = run(RobustConfig(tint_record_frames=30, tint_update_slack=None), 3.0)
    assert [round(s.t, 1) for s in find_switches(every_frame)] == [2.1]
    guarded = run(RobustConfig(), 6.5)
    assert find_switches(guarded) == []
    assert any(f.state is TrackState.LOST for f in guarded.frames)
    assert all(f.state is TrackState.TRACKING and iou(f.box, f.truth) > 0.5 for f in guarded.frames[-5:])


@pytest.mark.parametrize('seed', [4, 5])
def test_a_look_alike_of_the_targets_own_colours_met_beside_it_is_told_apart_by_the_target_model(
        robust, seed) -> None:
    """The look-alike (colour likeness 0.92-0.95: too close to be remembered as a rival) stands beside the
    target, then moves onto the spot where the target vanished: by colours alone it is tracked with full
    confidence; the target model, which learnt it as one of the other peaks, never takes it."""
    frames, boxes, look_alike = scene_ = look_alike_beside_then_in_place(recolour=0.1, seed=seed)
    assert similarity(appearance(frames[0], boxes[0]), appearance(frames[0], look_alike[0])) > 0.9
    assert tracking_the_look_alike(robust, RobustConfig(target_model=False), *scene_, followed=11) >= 10
    assert tracking_the_look_alike(robust, RobustConfig(target_model=True), *scene_, followed=11) == 0


def test_a_zoom_that_changes_the_targets_colours_does_not_lose_it_with_the_own_likeness_rule(robust) -> None:
    """The demo's scene: in its first 2 s the head zooms onto a small target, whose colour likeness falls
    within a frame (0.92 to 0.78) while the network stays sure. The own-likeness rule waits for a record
    of 30 frames and lowers its bar as the box's size leaves the sizes recorded: the target is kept."""
    tracker = RobustTracker(robust.backend, robust.config, robust.network_config, RobustConfig(own_slack=0.1))
    run = run_loop(tracker, 7, seconds=3.0, target_speed=1.0, distractors=2)
    sides = [math.sqrt(f.truth[2] * f.truth[3]) for f in run.frames]
    assert sides[-1] > 2 * sides[0]  # the zoom happened
    assert min(f.decision.candidates[f.decision.chosen].similarity for f in run.frames) < 0.85
    assert all(f.state is TrackState.TRACKING for f in run.frames)
    assert np.mean([iou(f.box, f.truth) for f in run.frames]) > 0.7


def test_a_fast_slew_keeps_the_target_with_the_head_motion_and_loses_it_without(robust) -> None:
    world = PtzWorld(seed=2, distractors=0, target_speed=0.01)
    azimuth, elevation, _ = world.target_direction(0.0)
    # The head jerks 0.25 rad (about 140 px) left and right every frame, past the search window.
    states = [HeadState(pan=azimuth + 0.25 * (i % 2), tilt=-elevation) for i in range(24)]
    rendered = [world.render(s, 0.0) for s in states]
    views = [view(s.pan, s.tilt) for s in states]

    def hits(with_motion: bool) -> int:
        robust.init(rendered[0].image, rendered[0].box_xywh)
        results = [robust.track(r.image, camera_motion=(views[i], views[i + 1]) if with_motion else None)
                   for i, r in enumerate(rendered[1:])]
        return sum(iou(r.box_xywh, rendered[i].box_xywh) > 0.5 for i, r in enumerate(results, start=1))
    assert all(r.visible for r in rendered)
    assert hits(True) == len(rendered) - 1
    assert hits(False) < (len(rendered) - 1) / 2


def test_the_modes_are_the_official_tracker_and_the_robust_one() -> None:
    assert TRACKER_MODES == {'official': Tracker, 'robust': RobustTracker}
    tracker = RobustTracker.from_checkpoint(str(DEFAULT_MODEL), robust=RobustConfig(redetect=False),
                                            score_threshold=0.4)
    assert tracker.robust.redetect is False and tracker.config.score_threshold == 0.4
