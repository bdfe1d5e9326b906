"""Frame folders and ground-truth files in the OTB / UAV123 / GOT-10k layout."""
import math
import pathlib
import re
from typing import Iterable, List, Optional, Sequence, Tuple

import cv2
import numpy as np

IMAGE_SUFFIXES = ('.jpg', '.jpeg', '.png', '.bmp')
Box = Optional[Tuple[float, float, float, float]]


class SequenceError(ValueError):
    """A sequence folder or annotation file is malformed; the message names file and line."""


def list_frames(folder: pathlib.Path) -> List[pathlib.Path]:
    """Image files of a sequence in name order (`folder` or `folder`/img)."""
    folder = pathlib.Path(folder)
    if (folder / 'img').is_dir():
        folder = folder / 'img'
    if not folder.is_dir():
        raise SequenceError(f'{folder}: not a folder of frames')
    frames = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not frames:
        raise SequenceError(f'{folder}: no image files ({", ".join(IMAGE_SUFFIXES)})')
    return frames


def read_rgb(path: pathlib.Path) -> np.ndarray:
    """Read an image file as HxWx3 uint8 RGB."""
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise SequenceError(f'{path}: cannot read image')
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def parse_box_line(line: str, path: pathlib.Path, number: int) -> Box:
    """One x,y,w,h line (commas, tabs or spaces); NaN values or a zero size mean 'target absent'."""
    fields = [f for f in re.split(r'[,\s]+', line.strip()) if f]
    if len(fields) != 4:
        raise SequenceError(
            f'{path}:{number}: expected 4 values x,y,w,h, got {len(fields)}: {line.strip()!r}')
    try:
        values = tuple(float(f) for f in fields)
    except ValueError:
        raise SequenceError(f'{path}:{number}: not numbers: {line.strip()!r}') from None
    if any(math.isnan(v) for v in values) or values[2] <= 0 or values[3] <= 0:
        return None
    return values


def read_groundtruth(path: pathlib.Path) -> List[Box]:
    """All boxes of a groundtruth.txt; None where the target is absent."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise SequenceError(f'{path}: ground-truth file not found')
    lines = path.read_text().splitlines()
    return [parse_box_line(line, path, n) for n, line in enumerate(lines, 1) if line.strip()]


def groundtruth_array(path: pathlib.Path) -> np.ndarray:
    """`read_groundtruth` as an (N, 4) float array, with NaN rows where the target is absent."""
    rows = [b if b is not None else (math.nan,) * 4 for b in read_groundtruth(path)]
    return np.asarray(rows, dtype=np.float64).reshape(-1, 4)


def write_sequence(folder: pathlib.Path, frames: Iterable[np.ndarray], boxes: Sequence[Box],
                   suffix: str = '.png') -> pathlib.Path:
    """Write RGB frames as `folder`/img/000001<suffix>, ... and groundtruth.txt (NaN where absent)."""
    folder = pathlib.Path(folder)
    (folder / 'img').mkdir(parents=True, exist_ok=True)
    for index, frame in enumerate(frames, start=1):
        cv2.imwrite(str(folder / 'img' / f'{index:06d}{suffix}'), cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
    write_results(folder / 'groundtruth.txt', [b if b is not None else (math.nan,) * 4 for b in boxes])
    return folder


def write_results(path: pathlib.Path, boxes: Sequence[Sequence[float]]) -> None:
    """Write one x,y,w,h line per frame (the OTB results format)."""
    pathlib.Path(path).write_text(''.join(','.join(f'{v:.4f}' for v in box) + '\n' for box in boxes))
