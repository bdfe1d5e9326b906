"""Frames a camera sent that never reached tracker_node, counted from the publisher's sequence numbers.

With depth-1 best-effort QoS a frame that arrives while the previous one has not been taken yet
replaces it inside DDS, and the node's callback never sees it; the publication sequence numbers the
middleware attaches to each sample (MessageInfo) still tell how many went missing. Counted for one
publisher at a time: a number that goes backwards or jumps absurdly (a restarted camera, a second
publisher on the topic) starts the count afresh instead of being read as a gap.
"""
from typing import Optional

MAX_PLAUSIBLE_GAP = 1000


class TransportLosses:
    """Running count of frames lost between the publisher and this node."""

    def __init__(self) -> None:
        self.lost = 0
        self._last: Optional[int] = None

    def record(self, sequence: Optional[int]) -> int:
        """Take the sequence number of a received frame; returns how many were lost just before it.

        None or non-positive numbers (a middleware that does not provide them) count nothing.
        """
        if not sequence or sequence <= 0:
            return 0
        gap = 0
        if self._last is not None and self._last < sequence <= self._last + MAX_PLAUSIBLE_GAP:
            gap = sequence - self._last - 1
        self._last = sequence
        self.lost += gap
        return gap
