"""The catalogue of `../shared/data/catalogue`: tracks, still sets, unlabelled clips and held-out blobs."""
import json
import os
import re
from dataclasses import dataclass
from typing import Any, Dict, FrozenSet, List, Mapping, Optional, Tuple

from .git_objects import BuildError


@dataclass(frozen=True)
class TrackEntry:
    """One single-object track: frames in a folder of one repository, ground truth in another file."""

    name: str
    repo: str
    commit: str
    frames_dir: str
    first_frame: str
    last_frame: str
    gt_repo: str
    gt_commit: str
    gt_path: str
    gt_first_frame_number: int
    first_gt_line: int
    last_gt_line: Optional[int]
    first_frame_blob: str
    licence: str
    in_data_train: bool

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> 'TrackEntry':
        """From a sot.json entry, in any of its shapes.

        The shapes: first/last frame files with or without line numbers, or a `frame_files` text.
        """
        name = record.get('track', '?')
        try:
            if 'first_frame_file' in record:
                first, last = record['first_frame_file'], record['last_frame_file']
                if 'first_gt_line' in record:
                    first_line, last_line = int(record['first_gt_line']), int(record['last_gt_line'])
                else:   # the 2026-12-23 shape: a ground-truth file of its own, line 1 = the first frame
                    first_line, last_line = 1, int(record['n_gt_lines'])
            else:
                match = re.search(r'([\w.-]+\.\w+)\.\.([\w.-]+\.\w+)', record['frame_files'])
                if not match:
                    raise BuildError(f'track {name}: cannot read the frame range in '
                                     f'{record["frame_files"]!r}')
                first, last = match.groups()
                first_line, last_line = 1, int(record['n_gt_lines'])
            return cls(name, record['repo'], record['commit'], record['frames_dir'], first, last,
                       record['gt_repo'], record['gt_commit'], record['gt_path'],
                       int(record['gt_first_frame_number']), first_line, last_line,
                       record.get('first_frame_blob', ''), str(record.get('licence', '')),
                       bool(record.get('in_data_train', False)))
        except KeyError as exc:
            raise BuildError(f'track {name}: sot.json entry lacks {exc}') from None


@dataclass(frozen=True)
class StillSet:
    """A set of photographs with object boxes in one repository."""

    name: str
    repo: str
    commit: str
    images_dirs: Tuple[str, ...]
    annotations: Tuple[str, ...]
    format: str
    licence: str

    @classmethod
    def from_record(cls, record: Mapping[str, Any], index: int) -> 'StillSet':
        """From a stills.json entry; the name is made unique from the dataset name and the repository."""
        label = f'{record.get("dataset", "set")}_{record["repo"]}'.lower()
        slug = re.sub(r'[^a-z0-9]+', '_', label).strip('_')
        return cls(f'{index:02d}_{slug[:60]}', record['repo'], record['commit'],
                   tuple(record['images_dir']), tuple(record['annotations']), record['format'],
                   str(record.get('licence', '')))

    @property
    def kind(self) -> str:
        """yolo, coco-json, voc-xml, pennfudan or dota."""
        lowered = self.format.lower()
        for kind in ('yolo', 'coco-json', 'voc-xml', 'pennfudan', 'dota'):
            if lowered.startswith(kind) or kind in lowered:
                return kind
        raise BuildError(f'still set {self.name}: unsupported annotation format {self.format!r}')


@dataclass(frozen=True)
class ClipEntry:
    """An unlabelled clip: a video file (`kind` 'video') or a folder of frames ('frames') in one repository.

    `blob` is the video's blob id, or for a folder of frames the blob id of its first frame.
    """

    name: str
    repo: str
    commit: str
    path: str
    blob: str
    kind: str
    frames: int
    camera_moves: bool
    licence: str

    @classmethod
    def from_record(cls, record: Mapping[str, Any], index: int) -> 'ClipEntry':
        """From a clips.json entry; the name is made unique from its index, repository and file name."""
        try:
            stem = os.path.splitext(os.path.basename(record['path'].rstrip('/')))[0]
            slug = re.sub(r'[^a-z0-9]+', '_', f'{record["repo"].split("/")[-1]}_{stem}'.lower()).strip('_')
            kind = str(record.get('kind', 'video'))
            if kind not in ('video', 'frames'):
                raise BuildError(f'clip {index} ({record["path"]}): unknown kind {kind!r}')
            return cls(f'clip{index:03d}_{slug[:48]}', record['repo'], record['commit'], record['path'],
                       record['blob'], kind, int(record.get('frames') or 0),
                       bool(record.get('camera_moves', True)), str(record.get('licence', '')))
        except KeyError as exc:
            raise BuildError(f'clip {index}: clips.json entry lacks {exc}') from None


def _slug(text: str) -> str:
    return re.sub(r'[^a-z0-9]+', '_', text.lower()).strip('_')


@dataclass(frozen=True)
class VosEntry:
    """A segmentation sequence of vos.json: a mask PNG per frame, frames as files or one mp4.

    Each object of `object_ids` becomes one track `<name>_<id>`; `palette` masks hold one id per object,
    binary ones (0/255) a single object.
    """

    name: str
    repo: str
    commit: str
    frames_dir: str          # '' when the frames are an mp4
    frames_video: str        # '' when the frames are files
    frame_suffix: str
    annotations_dir: str
    palette: bool
    object_ids: Tuple[int, ...]
    n_frames: int
    n_annotation_files: int
    first_frame_blob: str
    usable: bool
    quality: str
    licence: str

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> 'VosEntry':
        """From a vos.json entry; `track_usable_as_is: false` marks masks that make loose boxes."""
        sequence = record.get('sequence', '?')
        try:
            paths = record['paths']
            first = record['first_frame_file']
            return cls(f'davis_{_slug(sequence)}', record['repo'], record['commit'],
                       paths.get('frames_dir', ''), paths.get('frames_video', ''),
                       os.path.splitext(first.split(' ')[0])[1].lower(), paths['annotations_dir'],
                       'palette' in record['format'].lower(),
                       tuple(int(o['id']) for o in record['objects']), int(record['n_frames']),
                       int(record['n_annotation_files']), record.get('first_frame_blob', ''),
                       record.get('track_usable_as_is', True) is not False, str(record.get('quality', '')),
                       str(record.get('licence', '')))
        except KeyError as exc:
            raise BuildError(f'vos sequence {sequence}: vos.json entry lacks {exc}') from None


@dataclass(frozen=True)
class MotEntry:
    """A multi-object sequence of mot.json (MOT gt.txt, KITTI label_02 or UA-DETRAC XML).

    Each identity becomes one track `<name>_id<N>`; `kind` ('mot', 'kitti', 'detrac') picks the parser
    and the rule of which rows to keep and when the target is hidden (see mot.py).
    """

    name: str
    kind: str
    repo: str
    commit: str
    frames_dir: str
    annotation: str
    seqinfo: str
    first_frame_number: int
    frame_size: Tuple[int, int]
    n_frames: int
    n_annotation_lines: int
    first_frame_blob: str
    licence: str

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> 'MotEntry':
        """From a mot.json entry; the name is the dataset's short name and the sequence number."""
        sequence = record.get('sequence', '?')
        try:
            kind = _mot_kind(record['format'])
            digits = re.findall(r'\d+', sequence)
            prefix = {'mot': 'mot17_', 'kitti': 'kitti', 'detrac': 'detrac'}[kind]
            number = digits[1] if kind == 'mot' else digits[-1]   # MOT17-02-DPM: 02
            paths = record['paths']
            lines = record.get('n_annotation_lines', record.get('n_boxes'))
            return cls(f'{prefix}{number}', kind, record['repo'], record['commit'], paths['frames_dir'],
                       paths['annotation'], paths.get('seqinfo', ''), int(record['first_frame_number']),
                       (int(record['frame_size'][0]), int(record['frame_size'][1])), int(record['n_frames']),
                       int(lines), record.get('first_frame_blob', ''), str(record.get('licence', '')))
        except (KeyError, IndexError, TypeError) as exc:
            raise BuildError(f'mot sequence {sequence}: mot.json entry lacks {exc}') from None


def _mot_kind(text: str) -> str:
    lowered = text.lower()
    for marker, kind in (('detrac', 'detrac'), ('kitti', 'kitti'), ('mot', 'mot')):
        if marker in lowered:
            return kind
    raise BuildError(f'unsupported multi-object annotation format {text!r}')


@dataclass(frozen=True)
class Catalogue:
    """Everything the builder reads from the catalogue folder."""

    tracks: Tuple[TrackEntry, ...]
    stills: Tuple[StillSet, ...]
    heldout_blobs: FrozenSet[str]
    vos: Tuple[VosEntry, ...] = ()
    mot: Tuple[MotEntry, ...] = ()

    def track(self, name: str) -> TrackEntry:
        """Find the track called `name`; BuildError if the catalogue has none."""
        for entry in self.tracks:
            if entry.name == name:
                return entry
        raise BuildError(f'no track {name!r} in the catalogue')


def _read_json(path: str) -> List[Dict[str, Any]]:
    try:
        with open(path) as handle:
            data = json.load(handle)
    except (OSError, ValueError) as exc:
        raise BuildError(f'{path}: unreadable ({exc})') from None
    if not isinstance(data, list):
        raise BuildError(f'{path}: expected a list of entries')
    return data


def load_heldout(folder: str) -> FrozenSet[str]:
    """Read heldout_blobs.txt of a catalogue folder: the blob ids evaluation uses, never trained on."""
    heldout_path = os.path.join(folder, 'heldout_blobs.txt')
    try:
        with open(heldout_path) as handle:
            return frozenset(line.strip() for line in handle if line.strip())
    except OSError as exc:
        raise BuildError(f'{heldout_path}: unreadable ({exc}); the held-out list is required') from None


def load_clips(folder: str) -> Tuple[ClipEntry, ...]:
    """Read clips.json of a catalogue folder."""
    records = _read_json(os.path.join(folder, 'clips.json'))
    return tuple(ClipEntry.from_record(r, i) for i, r in enumerate(records))


def _read_optional(folder: str, name: str) -> List[Dict[str, Any]]:
    path = os.path.join(folder, name)
    return _read_json(path) if os.path.exists(path) else []


def load_catalogue(folder: str) -> Catalogue:
    """Read sot.json, stills.json, heldout_blobs.txt and (where present) vos.json and mot.json."""
    heldout = load_heldout(folder)
    tracks = tuple(TrackEntry.from_record(r) for r in _read_json(os.path.join(folder, 'sot.json')))
    still_records = _read_json(os.path.join(folder, 'stills.json'))
    stills = tuple(StillSet.from_record(r, i) for i, r in enumerate(still_records))
    vos = tuple(VosEntry.from_record(r) for r in _read_optional(folder, 'vos.json'))
    mot = tuple(MotEntry.from_record(r) for r in _read_optional(folder, 'mot.json'))
    return Catalogue(tracks, stills, heldout, vos, mot)
