"""Pseudo-labelled training tracks from unlabelled clips: proposals tracked by a teacher, kept if consistent.

Each clip is cut into segments of `segment` frames. At a segment's first frame the proposer's boxes
(moving objects, no labels) start the teacher, which tracks forward to the segment's last frame and
then backward from its last box. A track is kept only when the backward box at the first frame matches
the proposal (IoU ≥ `min_start_iou`), forward and backward agree on every frame (IoU ≥ `min_frame_iou`),
the box stays in the frame with a sane size and size change, and the target moves. Kept tracks are
written by `tracks.write_crop_track`, the layout of the builder's training tracks; each frame's
provenance says the box is a pseudo-label, names the teacher and gives the frame's forward-backward IoU.
"""
import hashlib
import math
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Dict, FrozenSet, Iterable, List, Optional, Sequence, Tuple

import cv2
import numpy as np

from ..evaluation.metrics import iou
from ..evaluation.trackers import NANOTRACK_FILES, SequenceTracker
from .catalogue import ClipEntry
from .clips import Frame, open_clip
from .git_objects import BuildError, RepositoryPool
from .proposals import Box, make_proposer, ProposalSettings
from .tracks import CropFrame, write_crop_track


LOST = 'teacher lost the target'
LEAVES = 'box leaves the frame'
SIZE = 'box too small or too large'
JUMP = 'box size changes too fast'
STILL = 'target does not move'
MISMATCH_START = 'backward box misses the proposal'
MISMATCH_FRAME = 'forward and backward disagree mid-track'
DUPLICATE = 'same object as a kept track'


@dataclass(frozen=True)
class LabelSettings:
    """Segmenting and the consistency checks."""

    segment: int = 60             # frames per track (measured: 60 keeps 2.2x the frames of 100)
    min_segment: int = 40         # a clip's last, shorter segment is used if it has this many frames
    min_start_iou: float = 0.65   # backward box at the first frame against the proposal
    min_frame_iou: float = 0.5    # forward against backward box, every frame
    min_side: float = 10.0        # px, any frame
    max_fraction: float = 0.6     # of the frame's width and height, any frame
    max_frames: int = 0           # frames read per clip (0: all): long clips give many similar tracks
    min_inside: float = 0.9       # share of the box inside the frame, any frame
    max_step: float = 1.25        # area ratio between consecutive frames
    max_growth: float = 3.0       # area ratio against the first frame
    min_travel: float = 0.25      # largest centre shift from the first frame, in target sizes
    proposals: ProposalSettings = field(default_factory=ProposalSettings)


@dataclass
class ClipReport:
    """What one clip gave: kept tracks and frames, refusals by reason, or why the clip itself was refused."""

    clip: str
    repo: str
    path: str
    blob: str
    camera_moves: bool
    method: str = ''
    refused: str = ''
    frames_catalogue: int = 0
    frames_decoded: int = 0
    segments: int = 0
    proposals: int = 0
    tracks: List[str] = field(default_factory=list)
    frames_written: int = 0
    refusals: Dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0


def teacher_digests(teacher_dir: str) -> Dict[str, str]:
    """SHA-256 of the teacher's model files, for the provenance."""
    digests = {}
    for name in NANOTRACK_FILES:
        with open(os.path.join(teacher_dir, name), 'rb') as handle:
            digests[name] = hashlib.sha256(handle.read()).hexdigest()
    return digests


def run_teacher(teacher: SequenceTracker, frames: Sequence[np.ndarray], box: Box) -> Optional[List[Box]]:
    """Boxes of `box`'s object on every frame (the first is `box`), or None when the teacher loses it."""
    teacher.init(frames[0], box)
    boxes = [tuple(box)]
    for image in frames[1:]:
        found = teacher.update(image)
        if found is None or found[2] <= 0 or found[3] <= 0:
            return None
        boxes.append(found)
    return boxes


def check_boxes(boxes: Sequence[Box], width: int, height: int, settings: LabelSettings) -> str:
    """Give why one pass's boxes are no usable track (size, frame, size change, no motion), or ''."""
    areas = [b[2] * b[3] for b in boxes]
    for box in boxes:
        inside = (min(width, box[0] + box[2]) - max(0.0, box[0])) * \
            (min(height, box[1] + box[3]) - max(0.0, box[1]))
        if min(box[2], box[3]) < settings.min_side or box[2] > settings.max_fraction * width or \
                box[3] > settings.max_fraction * height:
            return SIZE
        if inside < settings.min_inside * box[2] * box[3]:
            return LEAVES
    steps = [max(a, b) / min(a, b) for a, b in zip(areas, areas[1:])]
    if max(steps, default=1.0) > settings.max_step or \
            max(max(a, areas[0]) / min(a, areas[0]) for a in areas) > settings.max_growth:
        return JUMP
    centres = np.array([(b[0] + b[2] / 2, b[1] + b[3] / 2) for b in boxes])
    travel = float(np.max(np.linalg.norm(centres - centres[0], axis=1)))
    return STILL if travel < settings.min_travel * math.sqrt(areas[0]) else ''


def check_consistency(forward: Sequence[Box], backward: Sequence[Box],
                      settings: LabelSettings) -> Tuple[str, List[float]]:
    """('', per-frame forward-backward IoU) when the passes agree, else (the refusal reason, IoUs).

    `backward` is in frame order: backward[0] is where the backward pass ended, at the first frame.
    """
    ious = iou(forward, backward).tolist()
    if ious[0] < settings.min_start_iou:
        return MISMATCH_START, ious
    if min(ious) < settings.min_frame_iou:
        return MISMATCH_FRAME, ious
    return '', ious


def label_segment(teacher: SequenceTracker, frames: Sequence[np.ndarray], proposals: Sequence[Box],
                  settings: LabelSettings) -> Tuple[List[Tuple[List[Box], List[float]]], Counter]:
    """Track each proposal forward and back over the RGB `frames`: the kept (boxes, IoUs) and refusals."""
    height, width = frames[0].shape[:2]
    kept, refused = [], Counter()
    for proposal in proposals:
        forward = run_teacher(teacher, frames, proposal)
        reason = LOST if forward is None else check_boxes(forward, width, height, settings)
        if not reason:   # the backward pass only for a forward track worth keeping
            backward = run_teacher(teacher, frames[::-1], forward[-1])
            if backward is None:
                reason = LOST
            else:
                reason, ious = check_consistency(forward, backward[::-1], settings)
        if not reason and any(np.mean(iou(forward, other)) > 0.5
                              for other, _ in kept):
            reason = DUPLICATE
        if reason:
            refused[reason] += 1
        else:
            kept.append((forward, ious))
    return kept, refused


class ClipLabeller:
    """Labels clips one after another with one teacher, writing kept tracks under `out`/tracks."""

    def __init__(self, teacher: SequenceTracker, teacher_files: Dict[str, str], pool: RepositoryPool,
                 heldout: FrozenSet[str], out: str, settings: LabelSettings = LabelSettings()) -> None:
        self.teacher = teacher
        self.teacher_files = teacher_files
        self.pool = pool
        self.heldout = heldout
        self.tracks_dir = os.path.join(out, 'tracks')
        self.settings = settings

    def label(self, entry: ClipEntry) -> ClipReport:
        """Label one clip; a BuildError (missing mirror, held-out blob, undecodable video) refuses it."""
        started = time.monotonic()
        report = ClipReport(entry.name, entry.repo, entry.path, entry.blob, entry.camera_moves,
                            frames_catalogue=entry.frames)
        try:
            source = open_clip(entry, self.pool, self.heldout)
            self._label_frames(entry, source.commit, source.frames(), report)
        except BuildError as exc:
            report.refused = str(exc)
        report.seconds = round(time.monotonic() - started, 2)
        return report

    def _label_frames(self, entry: ClipEntry, commit: str, frames: Iterable[Frame],
                      report: ClipReport) -> None:
        proposer = make_proposer(entry.camera_moves, self.settings.proposals)
        report.method = proposer.method
        segment: List[Frame] = []
        proposals: List[Box] = []
        start = max(proposer.ready_after - proposer.delay, 0)
        for index, frame in enumerate(frames):
            if self.settings.max_frames and index >= self.settings.max_frames:
                break
            report.frames_decoded += 1
            proposer.feed(frame[0])
            if index - proposer.delay == start:
                proposals = proposer.propose()
            if index >= start:
                segment.append(frame)
            if len(segment) == self.settings.segment:
                self._finish_segment(entry, commit, segment, proposals, report)
                segment, proposals, start = [], [], start + self.settings.segment
        if len(segment) >= self.settings.min_segment:
            self._finish_segment(entry, commit, segment, proposals, report)

    def _finish_segment(self, entry: ClipEntry, commit: str, segment: Sequence[Frame],
                        proposals: Sequence[Box], report: ClipReport) -> None:
        report.segments += 1
        report.proposals += len(proposals)
        if not proposals:
            return
        rgb = [cv2.cvtColor(image, cv2.COLOR_BGR2RGB) for image, _ in segment]
        kept, refused = label_segment(self.teacher, rgb, proposals, self.settings)
        for reason, count in refused.items():
            report.refusals[reason] = report.refusals.get(reason, 0) + count
        first = segment[0][1]['frame']
        for number, (boxes, ious) in enumerate(kept):
            name = f'{entry.name}_f{first:05d}_{number}'
            report.frames_written += self._write(entry, commit, name, segment, boxes, ious)
            report.tracks.append(name)

    def _write(self, entry: ClipEntry, commit: str, name: str, segment: Sequence[Frame],
               boxes: Sequence[Box], ious: Sequence[float]) -> int:
        frames = (CropFrame(image, box, box, {**record, 'label': 'pseudo', 'teacher': self.teacher.name,
                                              'consistency': round(iou, 4)})
                  for (image, record), box, iou in zip(segment, boxes, ious))
        header: Dict[str, Any] = {
            'track': name, 'clip': entry.name, 'repo': entry.repo, 'commit': commit,
            'catalogue_commit': entry.commit, 'path': entry.path, 'blob': entry.blob,
            'licence': entry.licence,
            'label': 'pseudo', 'teacher': self.teacher.name, 'teacher_files': self.teacher_files,
            'consistency': {'start_iou': round(ious[0], 4), 'min_iou': round(min(ious), 4),
                            'mean_iou': round(float(np.mean(ious)), 4)}}
        return write_crop_track(os.path.join(self.tracks_dir, name), frames, header, f'track {name}')
