"""Which received frames tracker_node tracks: their size against the track's, their stamps against the clock.

Plain logic without ROS, so that a stray thumbnail, a camera switching stream profile or a driver that
stamps with its own clock are decided the same way in tests and in the node.
"""
import enum
from dataclasses import dataclass
from typing import Optional, Tuple

# A frame smaller than this on a side cannot hold a meaningful template or search crop.
MIN_FRAME_SIDE = 32
# Two resolutions whose width/height ratios differ by less than this are the same picture rescaled.
ASPECT_TOLERANCE = 0.01
# Ages beyond these cannot be latency on a shared clock: the stamps come from another clock.
MAX_PLAUSIBLE_AGE_MS = 60_000.0
MAX_FUTURE_MS = 1_000.0


class SizeVerdict(enum.Enum):
    """What to do with a frame, given its size and the track's."""

    TRACK = 'track'          # same size as the track (or nothing tracked yet)
    RESCALE = 'rescale'      # same aspect ratio: scale the track, then track
    IGNORE = 'ignore'        # another shape, not (yet) persistent: skip the frame
    RESTART = 'restart'      # another shape for long enough: the track ends


@dataclass(frozen=True)
class SizeDecision:
    """A verdict, and for RESCALE the (x, y) factors from the old resolution to the new."""

    verdict: SizeVerdict
    scale: Tuple[float, float] = (1.0, 1.0)


def too_small(height: int, width: int) -> bool:
    """Tell whether a frame is too small to crop a target from."""
    return min(height, width) < MIN_FRAME_SIDE


class ResolutionGate:
    """Tells a persistent change of resolution from a stray frame of another size."""

    def __init__(self, frames_to_restart: int) -> None:
        self.frames_to_restart = frames_to_restart
        self._streak: Tuple[Optional[Tuple[int, int]], int] = (None, 0)

    def decide(self, track_size: Optional[Tuple[int, int]], size: Tuple[int, int]) -> SizeDecision:
        """Verdict for a frame of `size` (height, width) while tracking at `track_size` (None: idle)."""
        if track_size is None or size == track_size:
            self._streak = (None, 0)
            return SizeDecision(SizeVerdict.TRACK)
        (old_h, old_w), (new_h, new_w) = track_size, size
        if abs((new_w / new_h) / (old_w / old_h) - 1.0) < ASPECT_TOLERANCE:
            self._streak = (None, 0)
            return SizeDecision(SizeVerdict.RESCALE, (new_w / old_w, new_h / old_h))
        seen, count = self._streak
        count = count + 1 if seen == size else 1
        self._streak = (size, count)
        if count >= self.frames_to_restart:
            self._streak = (None, 0)
            return SizeDecision(SizeVerdict.RESTART)
        return SizeDecision(SizeVerdict.IGNORE)


class StampJudge:
    """Frame ages that can be trusted, and the notice that stamps come from another clock."""

    def __init__(self) -> None:
        self.foreign_seen = False

    def plausible(self, age_ms: Optional[float]) -> Optional[float]:
        """Return `age_ms` when it can be a latency on this node's clock, else None."""
        if age_ms is None:
            return None
        if -MAX_FUTURE_MS <= age_ms <= MAX_PLAUSIBLE_AGE_MS:
            return age_ms
        return None

    def first_foreign(self, age_ms: Optional[float]) -> bool:
        """Tell (once) that `age_ms` is the first age seen of a stamp on another clock."""
        if age_ms is None or self.plausible(age_ms) is not None or self.foreign_seen:
            return False
        self.foreign_seen = True
        return True
