"""What the robust tracker saw and weighed in one frame, kept for diagnosis.

A look-alike switch is a decision among peaks; to say which rule let it through, the audit needs each
peak's score, motion gate and appearance, the prediction they were weighed against and the evidence the
state machine was given. Recording it costs a few tuples per frame.
"""
from dataclasses import dataclass
from typing import Optional, Tuple

from ..tracker import TrackState

Box = Tuple[float, float, float, float]


@dataclass(frozen=True)
class WeighedCandidate:
    """One peak as the choice weighed it."""

    box_xywh: Box
    score: float        # raw classification score
    ranked: float       # after the size penalty and the cosine window
    gate: float         # motion gate in (0, 1]: how well the box fits the prediction
    similarity: float   # colour likeness to the target (Bhattacharyya, 1: the same)
    rival_similarity: float  # likeness to the closest remembered look-alike
    value: float        # what the choice maximised
    learnt: float = 1.0  # the online target model's place for it (0: like other peaks, 1: the target)
    tint: float = 1.0    # mean-chroma likeness to the target (1: the same; 1.0 while that rule is off)


@dataclass(frozen=True)
class Decision:
    """One frame's choice: the peaks, which one won, the evidence and the state it led to.

    `phase` is `search` (a normal frame), `sweep` (LOST: one tile of the frame searched) or `reacquire`
    (LOST ended on a confirmed match).
    """

    phase: str
    predicted: Box
    candidates: Tuple[WeighedCandidate, ...]
    chosen: Optional[int]
    ambiguous: bool
    looks_right: bool
    jump: float
    state: TrackState

    @property
    def winner(self) -> Optional[WeighedCandidate]:
        """The chosen peak, or None when no peak was taken."""
        return None if self.chosen is None else self.candidates[self.chosen]
