"""Freed heap memory given back to the system now and then, for nodes that allocate frames.

A node allocates a frame-sized buffer many times a second. glibc keeps freed blocks in its heaps for
reuse; with several threads allocating and freeing buffers of hundreds of kilobytes the heaps fragment
and a node's RSS creeps up by megabytes an hour.
`malloc_trim` returns the free pages. (A fixed mmap threshold would keep RSS flat too, but maps and
faults in every frame buffer afresh: at 1280x720 it nearly doubled the latency.)
"""
import ctypes
import ctypes.util
import time
from typing import Callable, Optional

TRIM_INTERVAL_S = 10.0


def _malloc_trim() -> Optional[Callable[[int], int]]:
    name = ctypes.util.find_library('c')
    try:
        return getattr(ctypes.CDLL(name), 'malloc_trim', None) if name else None
    except OSError:
        return None


class HeapTrimmer:
    """Calls glibc's malloc_trim at most every `interval_s`; does nothing where libc is not glibc."""

    def __init__(self, interval_s: float = TRIM_INTERVAL_S) -> None:
        self.interval_s = interval_s
        self._trim = _malloc_trim()
        self._last = time.monotonic()

    @property
    def available(self) -> bool:
        """Whether this C library can trim its heap."""
        return self._trim is not None

    def maybe_trim(self) -> bool:
        """Trim when the interval has passed since the last trim; True when it trimmed."""
        now = time.monotonic()
        if self._trim is None or now - self._last < self.interval_s:
            return False
        self._last = now
        self._trim(0)
        return True
