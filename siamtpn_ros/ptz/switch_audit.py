"""Look-alike switches in a loop run, each explained by what the tracker weighed when it happened.

A switch is the first frame of a span in which the tracker says TRACKING while its box is off the true
target: on a look-alike (the procedural world knows where they are), or anywhere else (real footage,
where only the target is labelled). The explanation comes from the robust tracker's `Decision` of that
frame: the peak it took and the peak on the target (when there was one), their scores, motion gates and
colour likeness, and the verdict: which rule chose the wrong peak, and which of the state's checks let
the wrong peak count as TRACKING.
"""
import math
from dataclasses import asdict, dataclass
from typing import List, Optional, Sequence

from siamtpn_core.robust.candidates import centre_distance
from siamtpn_core.robust.decision import Decision, WeighedCandidate
from siamtpn_core.tracker import TrackState
from .simulated_loop import iou, LoopFrame, LoopRun

ON_TARGET_IOU = 0.3   # a peak this close to the truth was the target
OFF_TARGET_IOU = 0.1  # a box this far from it is not following the target
ON_LOOK_ALIKE_IOU = 0.3

# What put the box on the wrong object.
CAUSES = ('reacquired a look-alike', 'target not among the peaks', 'chose by score',
          'chose by motion', 'chose by appearance', 'no decision recorded')


@dataclass(frozen=True)
class Switch:
    """One switch: when, onto what, what was weighed and why it went through."""

    t: float
    onto: str                    # 'look-alike' or 'elsewhere'
    cause: str                   # one of CAUSES
    state_checks: str            # which of the state's checks passed the wrong peak as TRACKING
    frames_off: int              # how long the TRACKING-off-target span lasted (frames)
    phase: str = ''
    taken_score: float = math.nan
    taken_similarity: float = math.nan
    taken_rival_similarity: float = math.nan
    taken_gate: float = math.nan
    target_score: float = math.nan   # the peak on the target, when one was among the candidates
    target_similarity: float = math.nan
    target_gate: float = math.nan
    jump_sides: float = math.nan     # taken box from the motion prediction, in target sides
    peaks: int = 0
    onset_score: float = math.nan    # the peak taken on the first TRACKING frame off the target
    onset_similarity: float = math.nan
    onset_rival_similarity: float = math.nan
    taken_learnt: float = math.nan   # the online target model's place for the taken peak and the target's
    target_learnt: float = math.nan
    taken_tint: float = math.nan     # mean-chroma likeness to the target of the taken peak and the target's
    target_tint: float = math.nan


def off_target(frame: LoopFrame) -> bool:
    """TRACKING with the box off the part of the true target in the frame (or with none of it there).

    The truth is the target's part inside the frame, zero when none is: a box on the visible part of
    a target mostly out of the frame is on the target.
    """
    if frame.state is not TrackState.TRACKING:
        return False
    return iou(frame.box, frame.truth) < OFF_TARGET_IOU


def find_switches(run: LoopRun) -> List[Switch]:
    """Every onset of a TRACKING-off-target span, explained."""
    frames = run.frames
    out = []
    index = 0
    while index < len(frames):
        if not off_target(frames[index]):
            index += 1
            continue
        end = index
        while end < len(frames) and off_target(frames[end]):
            end += 1
        out.append(explain(frames, index, end - index))
        index = end
    return out


def explain(frames: Sequence[LoopFrame], onset: int, frames_off: int) -> Switch:
    """Explain the switch at `frames[onset]` by the decision of the frame that first took the wrong box."""
    frame = frames[onset]
    onto = 'look-alike' if any(iou(frame.box, d) > ON_LOOK_ALIKE_IOU for d in frame.look_alikes) \
        else 'elsewhere'
    decision = _first_wrong_decision(frames, onset)
    if decision is None or decision.winner is None:
        return Switch(frame.t, onto, 'no decision recorded', '', frames_off)
    target = _target_peak(decision, frame)
    taken = decision.winner
    side = math.sqrt(max(decision.predicted[2] * decision.predicted[3], 1.0))
    onset = frame.decision.winner if frame.decision and frame.decision.winner else None
    return Switch(
        frame.t, onto, _cause(decision, target), _state_checks(frame.decision or decision), frames_off,
        decision.phase, taken.score, taken.similarity, taken.rival_similarity, taken.gate,
        *((target.score, target.similarity, target.gate) if target else (math.nan,) * 3),
        centre_distance(taken.box_xywh, decision.predicted) / side, len(decision.candidates),
        *((onset.score, onset.similarity, onset.rival_similarity) if onset else (math.nan,) * 3),
        taken_learnt=taken.learnt, target_learnt=target.learnt if target else math.nan,
        taken_tint=taken.tint, target_tint=target.tint if target else math.nan)


def _first_wrong_decision(frames: Sequence[LoopFrame], onset: int) -> Optional[Decision]:
    """Return the onset's decision, or an earlier one of the UNCERTAIN frames that led to it on the wrong box.

    The tracker often takes a look-alike while UNCERTAIN and only calls it TRACKING frames later; the
    choice that mattered is the first one in that run-up whose box is already off the target.
    """
    first = onset
    while first > 0 and frames[first - 1].state is TrackState.UNCERTAIN and frames[first - 1].decision \
            and frames[first - 1].decision.winner and _box_off(frames[first - 1]):
        first -= 1
    return frames[first].decision


def _box_off(frame: LoopFrame) -> bool:
    winner = frame.decision.winner
    return iou(winner.box_xywh, frame.truth) < OFF_TARGET_IOU


def _target_peak(decision: Decision, frame: LoopFrame) -> Optional[WeighedCandidate]:
    on = [c for c in decision.candidates if iou(c.box_xywh, frame.truth) >= ON_TARGET_IOU]
    return max(on, key=lambda c: c.value) if on else None


def _cause(decision: Decision, target: Optional[WeighedCandidate]) -> str:
    """Which factor of the choice put the taken peak above the target's."""
    if decision.phase == 'reacquire':
        return 'reacquired a look-alike'
    if target is None:
        return 'target not among the peaks'
    taken = decision.winner
    if target.ranked >= taken.ranked:   # the map preferred the target: motion or appearance turned it
        motion = taken.gate / max(target.gate, 1e-9)
        look = _likeness_factor(taken) / max(_likeness_factor(target), 1e-9)
        return 'chose by motion' if motion >= look else 'chose by appearance'
    return 'chose by score'


def _likeness_factor(candidate: WeighedCandidate) -> float:
    return candidate.value / max(candidate.ranked * candidate.gate, 1e-12)


def _state_checks(decision: Decision) -> str:
    """Name the checks a TRACKING frame passes that the wrong peak passed."""
    passed = []
    if not decision.ambiguous:
        passed.append('no rival peak elsewhere')
    if decision.looks_right:
        passed.append('colours close enough')
    if decision.jump <= 1.0:
        passed.append('near the prediction')
    return ', '.join(passed)


def switch_record(switch: Switch) -> dict:
    """Return the switch as a JSON-ready dict (NaNs as None)."""
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(switch).items()}
