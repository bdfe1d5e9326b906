"""`tracker_mode: robust`: the official search step with a trusted state, re-detection and more.

Distractor handling and the camera's own motion come with it too, each switchable.

Per frame: move the estimate by the head's rotation and zoom (ego-motion), predict the box with a
constant-velocity filter, search there with the network, take the map's distinct peaks, choose among
them by score, motion and appearance (template colours against remembered look-alikes, and against
how much the target has looked like itself), judge the state from several frames' evidence and, while
LOST, sweep the frame tile by tile until the template is found again and confirmed.
"""
import math
from dataclasses import dataclass, field, fields, replace
from typing import Dict, get_args, get_origin, get_type_hints, List, Optional, Sequence, Tuple, Union

import numpy as np

from ..backends import InferenceBackend
from ..errors import NotInitializedError
from ..models.config import SiamTPNConfig
from ..tracker import (box_at, class_scores, clip_box, load_parts, Tracker, TrackerConfig, TrackResult,
                       TrackState, windowed)
from ..validation import check_box, check_image
from .candidates import appearance, Candidate, centre_distance, peak_indices, similarity
from .decision import Decision, WeighedCandidate
from .ego_motion import CameraView, transfer_box
from .motion import BoxMotion
from .own_likeness import OwnLikeness
from .quality import FrameEvidence, QualitySettings, TrackQuality
from .redetection import RedetectionSchedule
from .target_model import descriptor, TargetModel
from .tint import mean_colour, tint_likeness

Box = Tuple[float, float, float, float]
CameraMotion = Tuple[CameraView, CameraView]  # the views of the previous and of this frame


@dataclass(frozen=True)
class RobustConfig:
    """The robust mode's mechanisms (each switchable) and their settings."""

    motion: bool = True          # search around a constant-velocity prediction, gate peaks by it
    distractors: bool = True     # choose peaks by appearance too, remember look-alikes
    redetect: bool = True        # while LOST, sweep the frame with the stored template
    ego_motion: bool = True      # move the prior by the head's own rotation and zoom
    size_rate: float = 0.6       # weight of a confident frame's size (times its score)
    window_influence: float = 0.3  # weight of the cosine window on the score map (official: 0.01)
    size_penalty: float = 0.15   # penalty on a change of box size or aspect ratio (SiamRPN's penalty_k)
    candidates: int = 3          # peaks considered per frame
    gate_sides: float = 1.0      # motion gate width, in target sides
    min_similarity: float = 0.5  # appearance (Bhattacharyya) below which a box does not look right
    distractor_weight: float = 0.5
    max_distractors: int = 8
    reacquire_score: float = 0.5
    # A box that looks more like a remembered look-alike than like the target, by more than this, is not
    # the target however it scores; re-acquisition, a jump to a new place, allows no margin (None: the
    # look-alikes only lower a peak's value). Real look-alike people pass within 0.1 while on target.
    rival_margin: Optional[float] = 0.1
    reacquire_rival_margin: Optional[float] = 0.0
    # While searching, a box must look as much like the target as the target has looked like itself
    # on its trusted frames (the low quantile of its own likeness) less this slack, else the frame is a
    # miss; None (the default): the fixed min_similarity only. Off by default: 0.1 cuts the loop's
    # look-alike switches by a half to four fifths but costs the real sequences 0.006 AUC
    # (docs/tracking_modes.md).
    own_slack: Optional[float] = None
    # A discriminant learnt online between the target's trusted boxes and the other peaks of those frames
    # (target_model.py): it weighs each peak's value, and a box it places below `target_model_bar`
    # (0: like the other peaks, 1: like the target) does not look right. Off by default: on the loop's
    # seeds 3000-3049 no fewer switches, and the six shared sequences lose 0.015 AUC (tracking_modes.md).
    target_model: bool = False
    target_model_weight: float = 0.5
    target_model_bar: float = 0.5
    # A box's mean chroma must be as close to the target's as the target's own has stayed on its trusted
    # frames (the low quantile of its record) less this slack, in searches and re-acquisition alike
    # (tint.py): a uniformly recoloured look-alike keeps the histogram, not the mean. None: off. 0.3 takes
    # the loop's switches from 18 to 5 at no cost on the real sequences (docs/tracking_modes.md).
    tint_slack: Optional[float] = 0.3
    # A likeness the mean chroma needs always, also before that record has its 30 frames. Off (0): 0.5
    # takes the loop's switches on seeds 2000-2049 from 31 to 9, but a zoom moves the target's own chroma
    # likeness down to 0.24 and the demo loses its target.
    tint_minimum: float = 0.0
    # Trusted frames the chroma record needs before its bar holds: 5, so that it guards the first 2 s too.
    tint_record_frames: int = 5
    # A trusted frame whose chroma likeness lies below the record's floor less this slack refreshes
    # neither the remembered look nor the record: a box sliding onto a look-alike that overlaps the
    # target would teach them its colours, and the bar would follow it. None: every trusted frame does.
    # With the 5-frame record: the loop's seeds 2000-2049 31 (24) -> 18 (11) switches, real sequences
    # unchanged; 0.15 gives 14 (5) but loses the demo's target in its zoom (docs/tracking_modes.md).
    tint_update_slack: Optional[float] = 0.2
    quality: QualitySettings = field(default_factory=QualitySettings)

    @classmethod
    def with_settings(cls, items: Sequence[str]) -> 'RobustConfig':
        """Return the defaults with NAME=VALUE changes (command lines), each parsed as its field's type."""
        defaults, hints = cls(), get_type_hints(cls)
        changes: Dict[str, object] = {}
        for item in items:
            name, _, value = item.partition('=')
            if name not in {f.name for f in fields(cls)} or name == 'quality' or not value:
                raise ValueError(f'{item!r}: write a robust-mode setting (RobustConfig field) as NAME=VALUE')
            kind, optional = _value_type(hints[name]), get_origin(hints[name]) is Union
            try:
                if value.lower() == 'none' and optional:
                    changes[name] = None
                elif kind is bool:
                    changes[name] = value.lower() in ('1', 'true', 'yes')
                else:
                    changes[name] = kind(value)
            except (TypeError, ValueError):
                raise ValueError(f'{item!r}: {name} takes {kind.__name__} values') from None
        return replace(defaults, **changes)


def _value_type(hint: object) -> type:
    """Return the type a setting's values take (float for Optional[float])."""
    if get_origin(hint) is Union:
        return next(arg for arg in get_args(hint) if arg is not type(None))
    return hint


@dataclass
class _Memory:
    """What the tracker keeps of the target's look."""

    template: Optional[np.ndarray]
    recent: Optional[np.ndarray]
    distractors: List[np.ndarray] = field(default_factory=list)
    tint: Optional[np.ndarray] = None         # the template's mean chroma
    recent_tint: Optional[np.ndarray] = None  # the mean chroma of the last trusted frames

    def tint_likeness(self, colour: Optional[np.ndarray]) -> float:
        """How close a mean chroma is to the target's (template or recent), in [0, 1]."""
        return max(tint_likeness(self.tint, colour), tint_likeness(self.recent_tint, colour))

    def likeness(self, signature: Optional[np.ndarray]) -> Tuple[float, float]:
        """(similarity to the target, similarity to the closest remembered look-alike)."""
        own = max(similarity(self.template, signature), similarity(self.recent, signature))
        rival = max((similarity(d, signature) for d in self.distractors), default=0.0)
        return own, rival


class RobustTracker(Tracker):
    """The official network and crops, with the robust mode's decisions around them."""

    def __init__(self, backend: InferenceBackend, config: TrackerConfig,
                 network_config: Optional[SiamTPNConfig] = None,
                 robust: RobustConfig = RobustConfig()) -> None:
        super().__init__(backend, config, network_config)
        self.robust = robust
        self._grid = self.network_config.feature_size(config.search_size)
        self._motion: Optional[BoxMotion] = None
        self._quality = TrackQuality()
        self._memory = _Memory(None, None)
        self._schedule: Optional[RedetectionSchedule] = None
        self._confirming: Optional[Box] = None
        self._reacquired = False  # re-acquired on the last frame: the next TRACKING is a recovery
        self._rivals: List[Candidate] = []  # this frame's look-alike peaks, remembered if it is trusted
        self._own = OwnLikeness()
        self._own_tint = OwnLikeness(min_frames=robust.tint_record_frames)
        self._model = TargetModel()
        self._peak_looks: List[Optional[np.ndarray]] = []  # this frame's peaks' target-model descriptors
        self._other_looks: List[Optional[np.ndarray]] = []  # those of the peaks away from the chosen one
        self.last_decision: Optional[Decision] = None  # what the last track() weighed (diagnosis)

    @classmethod
    def from_checkpoint(cls, path: str, backend: str = 'torch', threads: Optional[int] = 1,
                        precision: str = 'fp32', robust: RobustConfig = RobustConfig(),
                        **settings: object) -> 'RobustTracker':
        """Load a checkpoint as Tracker.from_checkpoint does, in robust mode."""
        return cls(*load_parts(path, backend, threads, precision, settings), robust=robust)

    def init(self, image: np.ndarray, box_xywh: Sequence[float]) -> None:
        """Take the template and its colours; forget motion, look-alikes and any re-detection."""
        super().init(image, box_xywh)
        signature = appearance(np.asarray(image), self._state)
        tint = mean_colour(np.asarray(image), self._state)
        self._memory = _Memory(signature, signature, tint=tint, recent_tint=tint)
        self._motion = BoxMotion(self._state)
        self._quality.reset()
        self._own.reset()
        self._own_tint.reset()
        self._model.reset()
        if self.robust.target_model:
            self._model.add(descriptor(np.asarray(image), self._state))
        self._schedule = self._confirming = None
        self._reacquired = False
        self.last_decision = None

    def reset(self) -> None:
        """Forget the target."""
        super().reset()
        self._motion, self._schedule, self._confirming = None, None, None

    def rescale(self, scale_x: float, scale_y: float) -> None:
        """Follow a change of image resolution."""
        super().rescale(scale_x, scale_y)
        if self._motion is not None:
            self._motion = BoxMotion(self._state)
        self._schedule = self._confirming = None  # tiles of the old frame size

    def track(self, image: np.ndarray, prior_xywh: Optional[Sequence[float]] = None,
              camera_motion: Optional[CameraMotion] = None) -> TrackResult:
        """Locate the target; `camera_motion` (previous view, this view) moves the prior first."""
        if self._state is None:
            raise NotInitializedError('track() called before init()')
        image = check_image(image)
        height, width = image.shape[:2]
        if camera_motion is not None and self.robust.ego_motion:
            self._follow_camera(*camera_motion)
        if self._status is TrackState.LOST and self.robust.redetect and prior_xywh is None:
            return self._redetect(image)
        predicted = self._motion.predict() if self.robust.motion else self._state
        prior = predicted if prior_xywh is None else check_box(prior_xywh, (height, width))
        prior = clip_box(prior, height, width, self.config.min_side)
        candidates = self._candidates(image, prior)
        weighed = self._weigh(image, candidates, predicted, gated=True)
        best, evidence = self._choose(candidates, weighed, predicted)
        state = self._quality.update(evidence, self._quality_settings())
        refresh = state is TrackState.TRACKING and self._refreshes(weighed[best])
        result = self._conclude(image, candidates[best], state, refresh)
        if state is TrackState.TRACKING:
            side = math.sqrt(self._state[2] * self._state[3])
            self._own.add(weighed[best].similarity, side)
            if self.robust.tint_slack is not None and refresh:
                self._own_tint.add(weighed[best].tint, side)
        self.last_decision = Decision('search', tuple(predicted), tuple(weighed), best, evidence.ambiguous,
                                      evidence.looks_right, evidence.jump, result.state)
        return result

    # --- one search ------------------------------------------------------------------------
    def _candidates(self, image: np.ndarray, prior: Sequence[float]) -> List[Candidate]:
        crop, (cls_logits, box_ltrb) = self._search(image, prior)
        score = raw = class_scores(cls_logits)
        if self.robust.size_penalty > 0:
            scale = self.config.search_size / crop.resize_factor  # crop units to image pixels
            score = score * shape_change_penalty(box_ltrb, self._state[2] / scale, self._state[3] / scale,
                                                 self.robust.size_penalty)
        ranked = windowed(score, self._window, self.robust.window_influence)
        count = self.robust.candidates if (self.robust.motion or self.robust.distractors) else 1
        height, width = image.shape[:2]
        out = []
        for index in peak_indices(ranked, self._grid, count, min_ratio=0.3):
            box = self._map_back(box_at(index, box_ltrb, self._grid), crop.resize_factor, prior)
            out.append(Candidate(index, float(raw[index]), float(ranked[index]),
                                 clip_box(box, height, width, self.config.min_side)))
        return out

    def _weigh(self, image: np.ndarray, candidates: List[Candidate], predicted: Sequence[float],
               gated: bool) -> List[WeighedCandidate]:
        """Each peak's motion gate, appearance and the value the choice maximises."""
        side = math.sqrt(predicted[2] * predicted[3])
        self._peak_looks = [descriptor(image, c.box_xywh) if self.robust.target_model else None
                            for c in candidates]
        out = []
        for candidate, look in zip(candidates, self._peak_looks):
            gate = self._gate(candidate.box_xywh, predicted, side) if gated else 1.0
            if self.robust.distractors:
                similar, rival = self._memory.likeness(appearance(image, candidate.box_xywh))
                likeness = similar - self.robust.distractor_weight * rival
            else:
                similar, rival, likeness = 1.0, 0.0, 1.0
            learnt = self._learnt_likeness(look)
            tint = self._memory.tint_likeness(mean_colour(image, candidate.box_xywh)) \
                if self.robust.tint_slack is not None else 1.0
            weight = self.robust.target_model_weight
            value = (candidate.ranked if gated else candidate.score) * gate * max(likeness, 0.01) \
                * (1 - weight + weight * learnt)
            out.append(WeighedCandidate(candidate.box_xywh, candidate.score, candidate.ranked, gate,
                                        similar, rival, value, learnt, tint))
        return out

    def _looks_right(self, candidate: WeighedCandidate, margin: Optional[float],
                     slack: Optional[float] = None) -> bool:
        """As like the target as it has looked like itself, and not clearly closer to a look-alike met."""
        side = math.sqrt(candidate.box_xywh[2] * candidate.box_xywh[3])
        bar = self._own.bar(self.robust.min_similarity, slack, side)
        tint_bar = self._own_tint.bar(self.robust.tint_minimum, self.robust.tint_slack, side)
        return candidate.similarity >= bar and candidate.learnt >= self._learnt_bar() and \
            candidate.tint >= tint_bar and (
                margin is None or candidate.rival_similarity - candidate.similarity < margin)

    def _learnt_likeness(self, look: Optional[np.ndarray]) -> float:
        if not self.robust.target_model or not self._model.active:
            return 1.0
        return self._model.likeness(look)

    def _learnt_bar(self) -> float:
        return self.robust.target_model_bar if self.robust.target_model else 0.0

    def _choose(self, candidates: List[Candidate], weighed: List[WeighedCandidate],
                predicted: Sequence[float]) -> Tuple[int, FrameEvidence]:
        """Return the index of the peak to take and what this frame says about the track."""
        side = math.sqrt(predicted[2] * predicted[3])
        values = [w.value for w in weighed]
        own = [w.similarity for w in weighed]
        best = int(np.argmax(values))
        chosen = candidates[best]
        rivals = [v for i, v in enumerate(values) if i != best
                  and centre_distance(candidates[i].box_xywh, chosen.box_xywh) > 1.5 * side]
        evidence = FrameEvidence(score=chosen.score,
                                 jump=centre_distance(chosen.box_xywh, predicted) / max(side, 1.0),
                                 ambiguous=any(v >= 0.7 * values[best] for v in rivals),
                                 looks_right=self._looks_right(weighed[best], self.robust.rival_margin,
                                                               self.robust.own_slack))
        apart = [i for i, c in enumerate(candidates)
                 if i != best and centre_distance(c.box_xywh, chosen.box_xywh) > 1.5 * side]
        self._other_looks = [self._peak_looks[i] for i in apart]
        self._rivals = [candidates[i] for i in apart
                        if candidates[i].ranked >= 0.5 * chosen.ranked and own[i] < own[best] - 0.05]
        return best, evidence

    def _gate(self, box: Sequence[float], predicted: Sequence[float], side: float) -> float:
        if not self.robust.motion:
            return 1.0
        sigma = self.robust.gate_sides * side + self._motion.centre_sigma
        return math.exp(-0.5 * (centre_distance(box, predicted) / sigma) ** 2)

    def _remember_rivals(self, image: np.ndarray) -> None:
        """Keep the look of this frame's rival peaks.

        Called on trusted frames only, for rivals that look less like the target than the chosen box:
        on a wrong object the real target would otherwise be learned as the look-alike.
        """
        rivals = [s for s in (appearance(image, c.box_xywh) for c in self._rivals) if s is not None]
        self._memory.distractors = (self._memory.distractors + rivals)[-self.robust.max_distractors:]

    # --- the decision ----------------------------------------------------------------------
    def _refreshes(self, chosen: WeighedCandidate) -> bool:
        """Whether a trusted frame on `chosen` may teach the remembered look."""
        slack = self.robust.tint_update_slack
        if slack is None or self.robust.tint_slack is None:
            return True
        side = math.sqrt(chosen.box_xywh[2] * chosen.box_xywh[3])
        return chosen.tint >= self._own_tint.bar(0.0, slack, side)

    def _conclude(self, image: np.ndarray, chosen: Candidate, state: TrackState,
                  refresh: bool) -> TrackResult:
        if state is TrackState.TRACKING:
            self._state = self._measured(chosen)
            if refresh:
                self._refresh_look(image)
            if self.robust.distractors:
                self._remember_rivals(image)
            if self.robust.target_model:
                self._model.add(descriptor(image, self._state), self._other_looks)
        elif state is TrackState.UNCERTAIN and self.robust.motion:
            # Coast on the prediction, slowing down: an untrusted box must not teach the filter a motion.
            self._motion.slow_down(0.8)
            self._state = self._motion.box
        elif state is TrackState.UNCERTAIN and not self._quality.missed:
            self._state = chosen.box_xywh
        recovered = self._set_status(state, image.shape[:2])
        return TrackResult(self._state, chosen.score, self._status, recovered)

    def _measured(self, chosen: Candidate) -> Box:
        """Position from the network, size smoothed over frames."""
        if self.robust.motion:
            self._motion.update(chosen.box_xywh, chosen.score, self.robust.size_rate)
            _, _, w, h = self._motion.box
        else:
            rate = min(1.0, self.robust.size_rate * chosen.score)
            w = (1 - rate) * self._state[2] + rate * chosen.box_xywh[2]
            h = (1 - rate) * self._state[3] + rate * chosen.box_xywh[3]
        x, y, cw, ch = chosen.box_xywh
        return x + cw / 2 - w / 2, y + ch / 2 - h / 2, w, h

    def _refresh_look(self, image: np.ndarray) -> None:
        signature = appearance(image, self._state)
        if signature is not None and self._memory.recent is not None:
            self._memory.recent = 0.9 * self._memory.recent + 0.1 * signature
        tint = mean_colour(image, self._state) if self.robust.tint_slack is not None else None
        if tint is not None and self._memory.recent_tint is not None:
            self._memory.recent_tint = 0.9 * self._memory.recent_tint + 0.1 * tint

    def _set_status(self, state: TrackState, frame_hw: Tuple[int, int]) -> bool:
        recovered = (self._status is TrackState.LOST or self._reacquired) and state is TrackState.TRACKING
        self._reacquired = False
        if state is TrackState.LOST and self._status is not TrackState.LOST:
            self._schedule = RedetectionSchedule(self._state, frame_hw[1], frame_hw[0],
                                                 self.config.search_factor)
            if self._motion is not None:
                self._motion.stop()  # a lost target's last velocity would carry the search away
        self._status = state
        return recovered

    def _quality_settings(self) -> QualitySettings:
        c = self.config
        return QualitySettings(**{**self.robust.quality.__dict__, 'track_score': c.score_threshold,
                                  'lost_after_frames': c.lost_after_frames})

    # --- lost: sweep and confirm --------------------------------------------------------------
    def _redetect(self, image: np.ndarray) -> TrackResult:
        height, width = image.shape[:2]
        if self._schedule is None:
            self._schedule = RedetectionSchedule(self._state, width, height, self.config.search_factor)
        prior = self._confirming or self._schedule.next_prior()
        prior = clip_box(prior, height, width, self.config.min_side)
        candidates = self._candidates(image, prior)
        weighed = self._weigh(image, candidates, prior, gated=False)
        best = self._best_match(weighed)
        if best is None:
            self._confirming = None
            result = TrackResult(self._state, candidates[0].score, self._status, False)
        elif self._confirming is None or centre_distance(candidates[best].box_xywh, self._confirming) > \
                0.5 * math.sqrt(self._confirming[2] * self._confirming[3]):
            self._confirming = candidates[best].box_xywh
            result = TrackResult(self._state, candidates[best].score, self._status, False)
        else:
            result = self._reacquire(candidates[best])
        self.last_decision = Decision('reacquire' if self._reacquired else 'sweep', tuple(prior),
                                      tuple(weighed), best, False, best is not None, 0.0, result.state)
        return result

    def _best_match(self, weighed: List[WeighedCandidate]) -> Optional[int]:
        """Return the index of the candidate that scores and looks most like the target, or None."""
        margin = self.robust.reacquire_rival_margin
        found = [(w.value, i) for i, w in enumerate(weighed) if w.score >= self.robust.reacquire_score
                 and (not self.robust.distractors or self._looks_right(w, margin))]
        return max(found, key=lambda item: item[0])[1] if found else None

    def _reacquire(self, best: Candidate) -> TrackResult:
        """Take the confirmed match as the target, UNCERTAIN until an ordinary search passes it too."""
        self._state = best.box_xywh
        self._motion = BoxMotion(self._state)
        self._quality.reset(best.score)
        self._schedule = self._confirming = None
        self._status = TrackState.UNCERTAIN
        self._reacquired = True
        return TrackResult(self._state, best.score, self._status, False)

    # --- the head's motion -------------------------------------------------------------------
    def _follow_camera(self, before: CameraView, after: CameraView) -> None:
        moved = transfer_box(self._state, before, after)
        if moved is None:
            return
        self._state = moved
        if self._motion is not None:
            self._motion.shift(moved)
        if self._schedule is not None:
            self._schedule.last_box = moved
        if self._confirming is not None:
            self._confirming = transfer_box(self._confirming, before, after)


def shape_change_penalty(box_ltrb: np.ndarray, width: float, height: float, k: float) -> np.ndarray:
    """Per point of the map, exp(-k (r s - 1)), SiamRPN's scale penalty.

    s and r are the changes (>= 1) of the padded size and of the aspect ratio of the point's box against
    the target's `width` x `height`, in the same (crop) units. Steady sizes are what real targets do
    between frames; a box that suddenly doubles is more often a look-alike or background.
    """
    w = np.maximum(box_ltrb[:, 0] + box_ltrb[:, 2], 1e-6)
    h = np.maximum(box_ltrb[:, 1] + box_ltrb[:, 3], 1e-6)
    s = _padded_size(w, h) / _padded_size(width, height)
    r = (width / height) / (w / h)
    change = np.maximum(s, 1 / s) * np.maximum(r, 1 / r)
    return np.exp(-(change - 1.0) * k)


def _padded_size(w, h):
    pad = (w + h) / 2
    return np.sqrt((w + pad) * (h + pad))
