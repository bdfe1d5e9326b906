"""Multi-object sequences (mot.json) to one track per identity: MOT gt.txt, KITTI label_02, UA-DETRAC XML.

Which rows are kept, when a target counts as mostly hidden (absent) and which regions are to be kept
out of negatives, per format (`RULES`):

- MOT: rows with consider = 1 and class 1 (pedestrian); visibility < 0.5 is absent; the people that
  are not targets (consider 0, classes 2 person on vehicle, 7 static person, 8 distractor) are ignored
  regions.
- KITTI: every row with a track id (cars, vans, cyclists, pedestrians ...); occluded >= 2 (largely
  occluded or unknown) or truncated >= 2 (heavily truncated) is absent; DontCare rows are ignored regions.
- UA-DETRAC: every target; truncation_ratio plus the share of its box covered by its `region_overlap`
  boxes >= 0.5 is absent; the sequence's `ignored_region` boxes are ignored regions in every frame.
"""
import re
import xml.etree.ElementTree as ElementTree
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .annotations import Box
from .catalogue import MotEntry
from .git_objects import BuildError, GitRepository, RepositoryPool, TreeFile
from .tracks import frame_number, IMAGE_SUFFIXES
from .video_tracks import check_blobs, FrameRef, FrameStore, open_exact, SceneTracks, usable_box

MOT_MIN_VISIBILITY = 0.5
MOT_TARGET_CLASSES = (1,)
MOT_IGNORED_CLASSES = (2, 7, 8)
KITTI_HIDDEN_OCCLUSION = 2
KITTI_HIDDEN_TRUNCATION = 2
DETRAC_MAX_HIDDEN = 0.5
RULES = {
    'mot': 'consider=1 and class 1; absent: visibility < 0.5 or a side < 12 px; ignored: consider=0 '
           'classes 2, 7, 8',
    'kitti': 'rows with a track id; absent: occluded >= 2 or truncated >= 2 or a side < 12 px; '
             'ignored: DontCare',
    'detrac': 'every target; absent: truncation_ratio + share covered by region_overlap >= 0.5 or a '
              'side < 12 px; ignored: ignored_region',
}


@dataclass(frozen=True)
class Observation:
    """One row: an identity's box in one frame (annotation frame number) and whether it is mostly hidden."""

    frame: int
    identity: int
    box: Box
    hidden: bool
    label: str


@dataclass
class SequenceLabels:
    """Every kept row of a sequence, its ignored regions and the number of rows of the file."""

    observations: List[Observation] = field(default_factory=list)
    ignored: Dict[int, List[Box]] = field(default_factory=lambda: defaultdict(list))
    ignored_everywhere: List[Box] = field(default_factory=list)
    rows: int = 0

    def regions(self, frame: int) -> Tuple[Box, ...]:
        """Return the regions to keep out of negatives in one frame."""
        return tuple(self.ignored.get(frame, ())) + tuple(self.ignored_everywhere)


def _numbers(fields: Sequence[str], where: str) -> List[float]:
    try:
        return [float(f) for f in fields]
    except ValueError:
        raise BuildError(f'{where}: not numbers: {" ".join(fields)!r}') from None


def parse_mot(text: str, where: str) -> SequenceLabels:
    """MOT gt.txt: frame,id,left,top,width,height,consider,class,visibility."""
    labels = SequenceLabels()
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        labels.rows += 1
        values = _numbers(line.split(','), f'{where}:{number}')
        if len(values) < 9:
            raise BuildError(f'{where}:{number}: expected 9 columns, got {len(values)}')
        frame, identity, box = int(values[0]), int(values[1]), tuple(values[2:6])
        consider, label, visibility = int(values[6]), int(values[7]), values[8]
        if consider == 1 and label in MOT_TARGET_CLASSES:
            labels.observations.append(Observation(frame, identity, box, visibility < MOT_MIN_VISIBILITY,
                                                   'pedestrian'))
        elif consider == 0 and label in MOT_IGNORED_CLASSES:
            labels.ignored[frame].append(box)
    return labels


def parse_kitti(text: str, where: str) -> SequenceLabels:
    """KITTI tracking label_02: frame track_id type truncated occluded alpha x1 y1 x2 y2 ..."""
    labels = SequenceLabels()
    for number, line in enumerate(text.splitlines(), 1):
        fields = line.split()
        if not fields:
            continue
        labels.rows += 1
        if len(fields) < 10:
            raise BuildError(f'{where}:{number}: expected at least 10 columns, got {len(fields)}')
        values = _numbers(fields[:2] + fields[3:10], f'{where}:{number}')
        frame, identity, truncated, occluded = int(values[0]), int(values[1]), values[2], values[3]
        x1, y1, x2, y2 = values[5:9]
        box = (x1, y1, x2 - x1, y2 - y1)
        if identity < 0 or fields[2] == 'DontCare':
            labels.ignored[frame].append(box)
            continue
        hidden = occluded >= KITTI_HIDDEN_OCCLUSION or truncated >= KITTI_HIDDEN_TRUNCATION
        labels.observations.append(Observation(frame, identity, box, hidden, fields[2]))
    return labels


def covered_share(box: Box, regions: Sequence[Box]) -> float:
    """Return the share of `box` covered by the union of `regions` (counted on a 1 px grid)."""
    width, height = int(np.ceil(box[2])), int(np.ceil(box[3]))
    if width <= 0 or height <= 0 or not regions:
        return 0.0
    covered = np.zeros((height, width), bool)
    for x, y, w, h in regions:
        x1, y1 = int(np.floor(x - box[0])), int(np.floor(y - box[1]))
        x2, y2 = int(np.ceil(x + w - box[0])), int(np.ceil(y + h - box[1]))
        covered[max(0, y1):max(0, y2), max(0, x1):max(0, x2)] = True
    return float(covered.mean())


def _xml_box(node: ElementTree.Element, where: str) -> Box:
    try:
        return tuple(float(node.get(k)) for k in ('left', 'top', 'width', 'height'))
    except (TypeError, ValueError):
        raise BuildError(f'{where}: a box without numeric left/top/width/height') from None


def parse_detrac(text: str, where: str) -> SequenceLabels:
    """UA-DETRAC XML: <frame num><target id><box/><attribute truncation_ratio/><occlusion>...</target>."""
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise BuildError(f'{where}: malformed xml ({exc})') from None
    labels = SequenceLabels()
    for region in root.iter('ignored_region'):
        labels.ignored_everywhere += [_xml_box(b, where) for b in region.iter('box')]
    for frame_node in root.iter('frame'):
        frame = int(frame_node.get('num', -1))
        for target in frame_node.iter('target'):
            labels.rows += 1
            box = _xml_box(target.find('box'), f'{where} frame {frame}')
            attribute = target.find('attribute')
            truncation = float(attribute.get('truncation_ratio', 0)) if attribute is not None else 0.0
            overlaps = [_xml_box(r, where) for r in target.iter('region_overlap')]
            hidden = truncation + covered_share(box, overlaps) >= DETRAC_MAX_HIDDEN
            label = attribute.get('vehicle_type', 'vehicle') if attribute is not None else 'vehicle'
            labels.observations.append(Observation(frame, int(target.get('id')), box, hidden, label))
    return labels


PARSERS = {'mot': parse_mot, 'kitti': parse_kitti, 'detrac': parse_detrac}


def list_frames(entry: MotEntry, repo: GitRepository) -> List[TreeFile]:
    """List the frame files in order; BuildError when they are not the catalogue's consecutive frames."""
    where = f'mot {entry.name} ({entry.repo}:{entry.frames_dir})'
    files = sorted((f for f in repo.list_folder(entry.frames_dir)
                    if f.name.lower().endswith(IMAGE_SUFFIXES)), key=lambda f: f.name)
    numbers = [frame_number(f.name) for f in files]
    expected = list(range(entry.first_frame_number, entry.first_frame_number + entry.n_frames))
    if numbers != expected:
        raise BuildError(f'{where}: {len(files)} frames numbered {numbers[:1]}..{numbers[-1:]}, the '
                         f'catalogue says {entry.n_frames} from {entry.first_frame_number}')
    if entry.first_frame_blob and files[0].blob != entry.first_frame_blob:
        raise BuildError(f'{where}: first frame blob {files[0].blob} differs from the catalogue\'s '
                         f'{entry.first_frame_blob}')
    return files


def _check_counts(entry: MotEntry, repo: GitRepository, labels: SequenceLabels) -> None:
    where = f'mot {entry.name} ({entry.repo}:{entry.annotation})'
    if labels.rows != entry.n_annotation_lines:
        raise BuildError(f'{where}: {labels.rows} annotation rows, the catalogue says '
                         f'{entry.n_annotation_lines}')
    frames = {o.frame for o in labels.observations} | set(labels.ignored)
    last = entry.first_frame_number + entry.n_frames - 1
    outside = sorted(f for f in frames if not entry.first_frame_number <= f <= last)
    if outside:
        raise BuildError(f'{where}: rows for frame {outside[0]}, outside the {entry.n_frames} frames '
                         f'{entry.first_frame_number}..{last}')
    if entry.seqinfo:
        match = re.search(r'seqLength\s*=\s*(\d+)', repo.read_text(entry.seqinfo))
        if not match or int(match.group(1)) != entry.n_frames:
            raise BuildError(f'{where}: {entry.seqinfo} gives seqLength {match and match.group(1)}, the '
                             f'catalogue {entry.n_frames} frames')


def mot_tracks(entry: MotEntry, pool: RepositoryPool, heldout: Sequence[str]) -> SceneTracks:
    """Check a sequence and cut one track per identity (< 30 usable frames: skipped)."""
    where = f'mot {entry.name} ({entry.repo})'
    repo = open_exact(pool, entry.repo, entry.commit, where)
    files = list_frames(entry, repo)
    annotation_blob = repo.blob_of(entry.annotation)
    labels = PARSERS[entry.kind](repo.read_text(entry.annotation), f'{entry.repo}:{entry.annotation}')
    _check_counts(entry, repo, labels)
    frames = [FrameRef(f'{entry.frames_dir}/{f.name}', f.blob) for f in files]
    check_blobs(frames + [FrameRef(entry.annotation, annotation_blob)], {f.blob: f.size for f in files},
                heldout, where)
    by_identity: Dict[int, List[Observation]] = defaultdict(list)
    for observation in labels.observations:
        by_identity[observation.identity].append(observation)
    ignored = [labels.regions(entry.first_frame_number + i) for i in range(len(frames))]
    header = {'repo': entry.repo, 'commit': repo.commit, 'catalogue_commit': entry.commit,
              'frames_dir': entry.frames_dir, 'annotation': entry.annotation,
              'annotation_blob': annotation_blob, 'rule': RULES[entry.kind],
              'ignored_regions': 'per frame, frame pixels (x, y, w, h): keep out of negatives',
              'licence': entry.licence}
    scene = SceneTracks([], {}, FrameStore(repo))
    for identity in sorted(by_identity):
        boxes = _identity_boxes(entry, by_identity[identity], f'{where} id {identity}')
        scene.add(f'{entry.name}_id{identity}', frames, boxes, ignored,
                  {**header, 'identity': identity, 'label': by_identity[identity][0].label})
    return scene


def _identity_boxes(entry: MotEntry, observations: Sequence[Observation], where: str) -> List[Optional[Box]]:
    boxes: List[Optional[Box]] = [None] * entry.n_frames
    for o in observations:
        box = usable_box(o.box, entry.frame_size, f'{where} frame {o.frame}')
        boxes[o.frame - entry.first_frame_number] = None if o.hidden else box
    return boxes
