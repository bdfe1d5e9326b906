"""The robust tracker's decision trace and the look-alike switch audit built on it."""
import json
import math
import os
import subprocess
import sys

import pytest

from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.robust import RobustTracker
from siamtpn_core.robust.decision import Decision, WeighedCandidate
from siamtpn_core.tracker import TrackState
from siamtpn_ros.ptz.simulated_loop import iou, LoopFrame, LoopRun
from siamtpn_ros.ptz.switch_audit import find_switches, switch_record
from conftest import ROOT
from robust_scenes import scene

TARGET = (100.0, 100.0, 40.0, 40.0)
LOOK_ALIKE = (300.0, 100.0, 40.0, 40.0)
NOTHING = (0.0, 0.0, 0.0, 0.0)  # the truth while no part of the target is in the frame


def peak(box, score=0.9, ranked=None, gate=1.0, similarity=0.8, rival=0.1) -> WeighedCandidate:
    ranked = score if ranked is None else ranked
    return WeighedCandidate(box, score, ranked, gate, similarity, rival,
                            ranked * gate * (similarity - 0.5 * rival))


def decided(candidates, chosen, state=TrackState.TRACKING, phase='search', predicted=TARGET) -> Decision:
    return Decision(phase, predicted, tuple(candidates), chosen, False, True, 0.2, state)


def frame(t, box, state, decision=None, truth=TARGET, visible=True) -> LoopFrame:
    return LoopFrame(t, truth, visible, box, state, state is TrackState.TRACKING, (LOOK_ALIKE,), (0.0, 0.0),
                     decision)


def on_target(t) -> LoopFrame:
    return frame(t, TARGET, TrackState.TRACKING, decided([peak(TARGET)], 0))


def test_a_span_tracking_a_look_alike_is_one_switch_chosen_by_score() -> None:
    wrong = decided([peak(TARGET, 0.6), peak(LOOK_ALIKE, 0.9)], 1)
    run = LoopRun([on_target(0.0), on_target(0.1)] + [frame(0.2 + 0.1 * i, LOOK_ALIKE, TrackState.TRACKING,
                                                            wrong) for i in range(5)] + [on_target(0.7)])
    [switch] = find_switches(run)
    assert (switch.t, switch.onto, switch.cause) == (0.2, 'look-alike', 'chose by score')
    assert switch.frames_off == 5
    assert (switch.taken_score, switch.target_score, switch.peaks) == (0.9, 0.6, 2)
    assert 'colours close enough' in switch.state_checks and 'no rival peak elsewhere' in switch.state_checks
    record = switch_record(switch)
    assert record['cause'] == 'chose by score' and record['taken_gate'] == 1.0


def test_the_cause_names_motion_or_appearance_when_the_map_preferred_the_target() -> None:
    by_motion = decided([peak(TARGET, 0.9, gate=0.2), peak(LOOK_ALIKE, 0.8, gate=1.0)], 1)
    by_look = decided([peak(TARGET, 0.9, similarity=0.55, rival=0.5),
                       peak(LOOK_ALIKE, 0.8, similarity=0.9, rival=0.0)], 1)
    for decision, cause in ((by_motion, 'chose by motion'), (by_look, 'chose by appearance')):
        run = LoopRun([on_target(0.0), frame(0.1, LOOK_ALIKE, TrackState.TRACKING, decision)])
        assert [s.cause for s in find_switches(run)] == [cause]


def test_no_peak_on_the_target_and_a_reacquired_look_alike_are_told_apart() -> None:
    absent = decided([peak(LOOK_ALIKE)], 0)
    reacquired = decided([peak(LOOK_ALIKE)], 0, phase='reacquire')
    run = LoopRun([on_target(0.0), frame(0.1, LOOK_ALIKE, TrackState.TRACKING, absent), on_target(0.2),
                   frame(0.3, LOOK_ALIKE, TrackState.LOST),
                   frame(0.4, LOOK_ALIKE, TrackState.TRACKING, reacquired)])
    causes = [(s.t, s.cause) for s in find_switches(run)]
    assert causes == [(0.1, 'target not among the peaks'), (0.4, 'reacquired a look-alike')]


def test_the_wrong_choice_made_while_uncertain_is_the_one_explained() -> None:
    coasting_wrong = decided([peak(TARGET, 0.7), peak(LOOK_ALIKE, 0.8)], 1, TrackState.UNCERTAIN)
    confirmed = decided([peak(LOOK_ALIKE, 0.95)], 0)
    run = LoopRun([on_target(0.0), frame(0.1, LOOK_ALIKE, TrackState.UNCERTAIN, coasting_wrong),
                   frame(0.2, LOOK_ALIKE, TrackState.TRACKING, confirmed)])
    [switch] = find_switches(run)
    assert switch.t == 0.2 and switch.cause == 'chose by score' and switch.target_score == 0.7


def test_tracking_while_the_target_is_hidden_counts_and_uncertain_frames_do_not() -> None:
    hidden = frame(0.1, LOOK_ALIKE, TrackState.TRACKING, decided([peak(LOOK_ALIKE)], 0), truth=NOTHING,
                   visible=False)
    held = frame(0.2, LOOK_ALIKE, TrackState.UNCERTAIN, decided([peak(LOOK_ALIKE)], 0))
    [switch] = find_switches(LoopRun([on_target(0.0), hidden, held, on_target(0.3)]))
    assert switch.t == 0.1 and switch.cause == 'target not among the peaks'
    assert math.isnan(switch.target_score)


def test_a_box_on_the_part_of_the_target_left_in_the_frame_is_on_the_target() -> None:
    """Less than half of the target inside the frame (not 'visible'), the box on that part: no switch."""
    part = (600.0, 100.0, 40.0, 60.0)
    edge = frame(0.1, (590.0, 98.0, 50.0, 62.0), TrackState.TRACKING, decided([peak(part)], 0), truth=part,
                 visible=False)
    assert find_switches(LoopRun([on_target(0.0), edge, on_target(0.2)])) == []
    beside = frame(0.1, (400.0, 98.0, 50.0, 62.0), TrackState.TRACKING, decided([peak(part)], 0), truth=part,
                   visible=False)
    assert len(find_switches(LoopRun([on_target(0.0), beside, on_target(0.2)]))) == 1


@pytest.fixture(scope='module')
def robust() -> RobustTracker:
    return RobustTracker.from_checkpoint(str(DEFAULT_MODEL))


def test_the_tracker_records_the_peaks_it_weighed_and_the_one_it_took(robust) -> None:
    """A look-alike 1.4 sides from the target: both are peaks, the target wins and looks more like itself."""
    frames, boxes = scene(8, lambda i: (300 + 2 * i, 180), lambda i: (392, 180))
    robust.init(frames[0], boxes[0])
    assert robust.last_decision is None
    for i, image in enumerate(frames[1:], start=1):
        result = robust.track(image)
        decision = robust.last_decision
        assert decision.phase == 'search' and decision.state is result.state
        assert iou(decision.winner.box_xywh, boxes[i]) > 0.5
        assert decision.winner.value == max(c.value for c in decision.candidates)
    others = [c for c in decision.candidates if c is not decision.winner]
    rival = max(others, key=lambda c: c.score)
    assert iou(rival.box_xywh, boxes[-1]) < 0.1 and rival.score > 0.3
    assert rival.similarity < decision.winner.similarity


def run_benchmark(*args: str, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, 'PYTHONPATH': str(ROOT)}
    return subprocess.run([sys.executable, str(ROOT / 'scripts' / 'benchmark_lookalikes.py'), *args],
                          cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_the_benchmark_counts_and_explains_the_switches_of_a_seed(tmp_path) -> None:
    """One seed without the look-alike rules (it takes look-alikes): table, JSON and audit agree."""
    result = run_benchmark('--seeds', '10', '--sequences', '', '--output', str(tmp_path / 'out'),
                           '--robust', 'rival_margin=none', 'reacquire_rival_margin=none', 'own_slack=none',
                           'tint_slack=none', cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    report = json.loads((tmp_path / 'out' / 'lookalikes.json').read_text())
    assert report['robust']['rival_margin'] is None
    [run] = report['runs']['procedural']
    summary = report['summary']['procedural']
    assert run['name'] == 'seed 10' and summary['runs'] == 1
    assert summary['switches'] == len(run['switches']) > 0
    assert sum(summary['causes'].values()) == summary['switches']
    assert run['frames_tracking_off'] == sum(s['frames_off'] for s in run['switches'])
    assert summary['tracking_off_share'] == pytest.approx(run['frames_tracking_off'] / run['frames_tracking'])
    assert '| procedural | 1 |' in (tmp_path / 'out' / 'lookalikes.md').read_text()
    assert all(s['taken_learnt'] == 1.0 for s in run['switches'])   # the target model is off: no say
    assert all(s['taken_tint'] == 1.0 for s in run['switches'])     # the mean-chroma rule is off too


def test_the_benchmark_refuses_unknown_settings_and_bad_seeds(tmp_path) -> None:
    for args in (['--robust', 'no_such_setting=1'], ['--seeds', 'ten']):
        result = run_benchmark(*args, '--sequences', '', '--output', str(tmp_path), cwd=tmp_path)
        assert result.returncode == 2 and 'benchmark_lookalikes:' in result.stderr, result.stderr
