"""TRACKING / UNCERTAIN / LOST from several frames' evidence, not one frame's peak score.

Evidence per frame: the chosen peak's score, how far the box jumped from where motion predicted it,
whether a rival peak of similar score stands elsewhere, and whether the box still looks like the
target. The score is smoothed over frames so that one weak frame does not drop the track and one
strong frame on a look-alike does not confirm it.
"""
from dataclasses import dataclass

from ..tracker import TrackState


@dataclass(frozen=True)
class FrameEvidence:
    """What one frame says about the track."""

    score: float
    jump: float          # distance from the predicted centre, in target sides
    ambiguous: bool      # a rival peak of similar score elsewhere
    looks_right: bool    # appearance close enough to the template


@dataclass(frozen=True)
class QualitySettings:
    """Thresholds of the state machine."""

    track_score: float = 0.3       # smoothed score needed for TRACKING (the node's score_threshold)
    lost_score: float = 0.15       # a frame below this (or not looking right) counts as a miss
    smoothing: float = 0.5         # weight of the newest frame in the smoothed score
    max_jump: float = 1.0          # a larger jump (in target sides) is not trusted at once
    lost_after_frames: int = 5     # misses in a row before LOST


class TrackQuality:
    """The state machine; `update` per tracked frame."""

    def __init__(self) -> None:
        self.smoothed = 1.0
        self.misses = 0

    def reset(self, score: float = 1.0) -> None:
        """Start over on a new (or re-acquired) target."""
        self.smoothed = score
        self.misses = 0

    @property
    def missed(self) -> bool:
        """Whether the last frame folded in was a miss (too low a score, or the wrong look)."""
        return self.misses > 0

    def update(self, evidence: FrameEvidence, s: QualitySettings) -> TrackState:
        """Fold in one frame and return the state it leaves."""
        self.smoothed = (1 - s.smoothing) * self.smoothed + s.smoothing * evidence.score
        miss = evidence.score < s.lost_score or not evidence.looks_right
        self.misses = self.misses + 1 if miss else 0
        if self.misses >= s.lost_after_frames:
            return TrackState.LOST
        trusted = not miss and evidence.jump <= s.max_jump and not evidence.ambiguous
        if trusted and self.smoothed >= s.track_score and evidence.score >= s.lost_score:
            return TrackState.TRACKING
        return TrackState.UNCERTAIN
