"""Where to look while the target is lost: tiles of the whole frame at the target's last scale.

Each tile is one ordinary search region (search_factor x the last target side), so a re-detection
frame costs what a tracking frame costs; the whole frame is covered in `len(tiles)` frames. Every
other frame looks again where the target was last seen, where it most often comes back.
"""
import math
from typing import List, Sequence, Tuple

Box = Tuple[float, float, float, float]


def tile_centres(width: int, height: int, side: float, overlap: float = 0.25) -> List[Tuple[float, float]]:
    """Centres of square tiles of `side` pixels covering a width x height frame with some overlap."""
    def axis(length: int) -> List[float]:
        if side >= length:
            return [length / 2.0]
        count = math.ceil((length - side) / (side * (1 - overlap))) + 1
        step = (length - side) / (count - 1)
        return [side / 2 + i * step for i in range(count)]
    return [(x, y) for y in axis(height) for x in axis(width)]


class RedetectionSchedule:
    """Hands out the prior box of each frame while lost."""

    def __init__(self, last_box: Sequence[float], width: int, height: int, search_factor: float,
                 overlap: float = 0.25) -> None:
        self.last_box = tuple(float(v) for v in last_box)
        _, _, w, h = self.last_box
        side = search_factor * math.sqrt(w * h)
        self.tiles = tile_centres(width, height, side, overlap)
        self.frames = 0

    def next_prior(self) -> Box:
        """Return the box to search around in the next frame (the last box's size, moved to a tile)."""
        self.frames += 1
        if self.frames % 2 == 1:
            return self.last_box
        _, _, w, h = self.last_box
        tile = self.tiles[(self.frames // 2 - 1) % len(self.tiles)]
        return tile[0] - w / 2, tile[1] - h / 2, w, h

    @property
    def frames_per_sweep(self) -> int:
        """Frames needed to search the whole frame once (tiles interleaved with the last position)."""
        return 2 * len(self.tiles)
