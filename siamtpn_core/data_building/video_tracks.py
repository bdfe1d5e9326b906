"""Single-object tracks cut from labelled multi-object videos (vos.json, mot.json), written like SOT tracks.

A track holds every frame from its target's first to its last usable frame; frames where the target is
hidden, too small or unlabelled are absent (`absence.label`, box 0,0,0,0) and cropped at the nearest
present box. `ignored` regions (DontCare, DETRAC's ignored regions, MOT's non-target people) are written
per frame to provenance.json in frame pixels (crop pixels = (x - x0) · scale): the track sampler draws no
negatives from tracks today, so they are kept there for one that will.
"""
import json
import os
import tempfile
from dataclasses import dataclass
from typing import Any, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple

import cv2
import numpy as np

from .annotations import Box
from .crops import clip_box
from .git_objects import BuildError, GitRepository, RepositoryPool
from .tracks import CropFrame, checked_box, decode, nearest_boxes, write_crop_track

MIN_FRAMES = 30      # the catalogue counts identity tracks of >= 30 frames with both sides >= 12 px
MIN_SIDE = 12.0
VIDEO_FRAME_QUALITY = 95   # validation frames decoded from an mp4, stored as JPEG


@dataclass(frozen=True)
class FrameRef:
    """One frame: a file of the repository (`video_frame` None) or frame k of an mp4 blob."""

    source: str
    blob: str
    video_frame: Optional[int] = None
    annotation_blob: str = ''


@dataclass(frozen=True)
class VideoTrack:
    """One target of a labelled video: frames, boxes (None: absent), regions to keep out of negatives."""

    name: str
    frames: Tuple[FrameRef, ...]
    boxes: Tuple[Optional[Box], ...]
    ignored: Tuple[Tuple[Box, ...], ...]
    header: Mapping[str, Any]

    @property
    def scene(self) -> str:
        """The sequence the track comes from: its name less the object suffix (`kitti0000_id3`)."""
        return scene_of(self.name)


def scene_of(track_name: str) -> str:
    """`davis_bmx_trees_1` → `davis_bmx_trees`, `kitti0000_id3` → `kitti0000`."""
    return track_name.rsplit('_', 1)[0]


def open_exact(pool: RepositoryPool, repo: str, commit: str, where: str) -> GitRepository:
    """Open the repository at exactly `commit`; BuildError when the mirror lacks it (HEAD may differ)."""
    repository = pool.get(repo, commit)
    if repository.commit != commit:
        raise BuildError(f'{where}: commit {commit} is not in the mirror of {repo} (its HEAD is '
                         f'{repository.commit[:10]}); the catalogue names the files at that commit')
    return repository


def check_blobs(frames: Sequence[FrameRef], sizes: Mapping[str, int], heldout: Sequence[str],
                where: str) -> None:
    """Refuse (BuildError) a frame or annotation missing from the mirror or held out for evaluation."""
    blobs = [(f.source, b) for f in frames for b in (f.blob, f.annotation_blob) if b]
    missing = [source for source, blob in blobs if sizes.get(blob, 0) < 0]
    if missing:
        raise BuildError(f'{where}: {len(missing)} files are absent from the mirror (e.g. {missing[0]})')
    held = sorted({source for source, blob in blobs if blob in heldout})
    if held:
        raise BuildError(f'{where}: {len(held)} frames are held out for evaluation (e.g. {held[0]}); '
                         'never trained on')


def usable_box(box: Box, size: Tuple[int, int], where: str) -> Optional[Box]:
    """Clip a box to the image (width, height); None when a side is under MIN_SIDE px.

    BuildError when none of the box is inside the image: the annotation does not belong to these frames.
    """
    clipped = clip_box(box, *size)
    if clipped[2] <= 0 or clipped[3] <= 0:
        raise BuildError(f'{where}: box {tuple(round(v, 1) for v in box)} lies outside the '
                         f'{size[0]}×{size[1]} image')
    return clipped if min(clipped[2], clipped[3]) >= MIN_SIDE else None


@dataclass
class SceneTracks:
    """The tracks of one sequence, the targets left out (name: why) and the store that reads its frames."""

    tracks: List[VideoTrack]
    skipped: Dict[str, str]
    store: 'FrameStore'

    def add(self, name: str, frames: Sequence[FrameRef], boxes: Sequence[Optional[Box]],
            ignored: Sequence[Sequence[Box]], header: Mapping[str, Any]) -> None:
        """Add the track from the first to the last present frame, or skip it (< MIN_FRAMES present)."""
        present = [i for i, b in enumerate(boxes) if b is not None]
        if len(present) < MIN_FRAMES:
            self.skipped[name] = (f'{len(present)} of {len(boxes)} frames usable (visible, sides >= '
                                  f'{MIN_SIDE:.0f} px); a track needs {MIN_FRAMES}')
            return
        span = slice(present[0], present[-1] + 1)
        self.tracks.append(VideoTrack(name, tuple(frames[span]), tuple(boxes[span]),
                                      tuple(tuple(r) for r in ignored[span]), dict(header)))


class FrameStore:
    """Decodes the frames of one repository: file blobs, or every frame of an mp4 blob once."""

    def __init__(self, repo: GitRepository) -> None:
        self.repo = repo
        self._videos: Dict[str, List[np.ndarray]] = {}

    def image(self, frame: FrameRef, where: str) -> np.ndarray:
        """Decode the frame to BGR uint8."""
        if frame.video_frame is None:
            return decode(self.repo.read(frame.blob), f'{where} {frame.source}')
        images = self.video(frame.blob, where)
        if frame.video_frame >= len(images):
            raise BuildError(f'{where}: {frame.source} has {len(images)} frames, not '
                             f'{frame.video_frame + 1}')
        return images[frame.video_frame]

    def encoded(self, frame: FrameRef, where: str) -> Tuple[bytes, str]:
        """Return the frame's bytes and suffix: the file itself, or a video frame as JPEG."""
        if frame.video_frame is None:
            return self.repo.read(frame.blob), os.path.splitext(frame.source)[1].lower()
        quality = [cv2.IMWRITE_JPEG_QUALITY, VIDEO_FRAME_QUALITY]
        data = cv2.imencode('.jpg', self.image(frame, where), quality)[1]
        return data.tobytes(), '.jpg'

    def video(self, blob: str, where: str) -> List[np.ndarray]:
        """Every frame of an mp4 blob, decoded with OpenCV from a temporary file."""
        if blob not in self._videos:
            self._videos[blob] = decode_video(self.repo.read(blob), where)
        return self._videos[blob]


def decode_video(data: bytes, where: str) -> List[np.ndarray]:
    """Decode a video file's bytes to BGR frames; BuildError when OpenCV cannot read it."""
    with tempfile.NamedTemporaryFile(suffix='.mp4') as handle:
        handle.write(data)
        handle.flush()
        capture = cv2.VideoCapture(handle.name)
        frames = []
        while capture.isOpened():
            ok, frame = capture.read()
            if not ok:
                break
            frames.append(frame)
        capture.release()
    if not frames:
        raise BuildError(f'{where}: the video does not decode (no frames read by OpenCV)')
    return frames


def _frame_record(frame: FrameRef, ignored: Sequence[Box]) -> Dict[str, Any]:
    record: Dict[str, Any] = {'source': frame.source, 'blob': frame.blob}
    if frame.video_frame is not None:
        record['video_frame'] = frame.video_frame
    if frame.annotation_blob:
        record['annotation_blob'] = frame.annotation_blob
    if ignored:
        record['ignored'] = [[round(v, 2) for v in box] for box in ignored]
    return record


def write_video_training_track(track: VideoTrack, store: FrameStore, folder: str) -> int:
    """Write the crop cache of a track in the GOT-10k layout (as SOT tracks); return the frames written."""
    where = f'track {track.name}'

    def frames() -> Iterator[CropFrame]:
        for frame, box, crop_at, ignored in zip(track.frames, track.boxes, nearest_boxes(track.boxes),
                                                track.ignored):
            yield CropFrame(store.image(frame, where), box, crop_at, _frame_record(frame, ignored))
    return write_crop_track(folder, frames(), {'track': track.name, **track.header}, where)


def write_video_validation_track(track: VideoTrack, store: FrameStore, folder: str) -> int:
    """Write a track at native resolution, `img/000001.jpg ...` and groundtruth.txt (evaluation layout)."""
    where = f'track {track.name}'
    os.makedirs(os.path.join(folder, 'img'), exist_ok=True)
    lines, provenance = [], []
    for index, (frame, box, ignored) in enumerate(zip(track.frames, track.boxes, track.ignored), 1):
        data, suffix = store.encoded(frame, where)
        image = decode(data, f'{where} {frame.source}')
        name = f'img/{index:06d}{suffix}'
        with open(os.path.join(folder, name), 'wb') as handle:
            handle.write(data)
        clipped = None if box is None else checked_box(box, image, f'{where} {frame.source}')
        lines.append('0,0,0,0' if clipped is None else ','.join(f'{v:.2f}' for v in clipped))
        provenance.append({'file': name, **_frame_record(frame, ignored)})
    with open(os.path.join(folder, 'groundtruth.txt'), 'w') as handle:
        handle.write('\n'.join(lines) + '\n')
    with open(os.path.join(folder, 'provenance.json'), 'w') as handle:
        json.dump({'track': track.name, **track.header, 'frames': provenance}, handle, indent=0)
    return len(lines)
