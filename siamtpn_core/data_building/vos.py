"""Segmentation sequences (vos.json) to one track per object: a box is the bounding box of its mask pixels."""
import io
import os
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from PIL import Image

from .annotations import Box
from .catalogue import VosEntry
from .git_objects import BuildError, GitRepository, RepositoryPool, TreeFile
from .tracks import decode
from .video_tracks import check_blobs, FrameRef, FrameStore, open_exact, SceneTracks, usable_box

BINARY_THRESHOLD = 128   # DAVIS-2016 masks are 0/255; anything from the upper half is the object


def read_mask(data: bytes, where: str) -> np.ndarray:
    """Decode a mask PNG to a 2-D array of its values (palette indices for mode P, grey levels for L)."""
    try:
        image = Image.open(io.BytesIO(data))
        image.load()
    except (OSError, ValueError) as exc:
        raise BuildError(f'{where}: mask does not decode ({exc})') from None
    if image.mode not in ('P', 'L', '1'):
        image = image.convert('L')
    mask = np.asarray(image)
    return mask.astype(np.uint8) if mask.dtype == bool else mask


def mask_box(pixels: np.ndarray) -> Optional[Box]:
    """Bounding box (x, y, w, h) of the True pixels; None when there are none."""
    rows, cols = np.flatnonzero(pixels.any(axis=1)), np.flatnonzero(pixels.any(axis=0))
    if not rows.size:
        return None
    return (float(cols[0]), float(rows[0]), float(cols[-1] - cols[0] + 1), float(rows[-1] - rows[0] + 1))


def mask_boxes(mask: np.ndarray, object_ids: Sequence[int], palette: bool) -> Dict[int, Optional[Box]]:
    """Each object's box in one mask: palette masks hold ids, binary ones a single object (any id given)."""
    if not palette:
        box = mask_box(mask >= BINARY_THRESHOLD) if mask.max(initial=0) > 1 else mask_box(mask > 0)
        return {object_id: box for object_id in object_ids}
    return {object_id: mask_box(mask == object_id) for object_id in object_ids}


def _stem(name: str) -> str:
    return os.path.splitext(name)[0]


def list_masks_and_frames(entry: VosEntry, repo: GitRepository) -> Tuple[List[TreeFile], List[FrameRef]]:
    """List the mask files in order and the frame of each; BuildError when frames and masks do not match."""
    where = f'vos {entry.name} ({entry.repo})'
    masks = sorted((f for f in repo.list_folder(entry.annotations_dir) if f.name.lower().endswith('.png')),
                   key=lambda f: f.name)
    if entry.frames_video:
        video = repo.blob_of(entry.frames_video)
        frames = [FrameRef(f'{entry.frames_video}#{k}', video, k, m.blob) for k, m in enumerate(masks)]
        count = entry.n_frames
    else:
        files = sorted((f for f in repo.list_folder(entry.frames_dir)
                        if f.name.lower().endswith(entry.frame_suffix)), key=lambda f: f.name)
        if [_stem(f.name) for f in files] != [_stem(m.name) for m in masks]:
            raise BuildError(f'{where}: {len(files)} frames and {len(masks)} masks do not pair up by name')
        frames = [FrameRef(f'{entry.frames_dir}/{f.name}', f.blob, None, m.blob)
                  for f, m in zip(files, masks)]
        count = len(files)
    if count != entry.n_frames or len(masks) != entry.n_annotation_files:
        raise BuildError(f'{where}: {count} frames and {len(masks)} masks, the catalogue says '
                         f'{entry.n_frames} frames and {entry.n_annotation_files} annotation files')
    first_blob = frames[0].blob if frames and not entry.frames_video else entry.first_frame_blob
    if entry.first_frame_blob and first_blob != entry.first_frame_blob:
        raise BuildError(f'{where}: first frame blob {frames[0].blob} differs from the catalogue\'s '
                         f'{entry.first_frame_blob}')
    return masks, frames


def _check_frame_size(entry: VosEntry, store: FrameStore, frames: Sequence[FrameRef], count: int,
                      mask_shape: Tuple[int, ...]) -> None:
    """Masks must lie on their frames: same size, and an mp4 must hold one frame per mask."""
    where = f'vos {entry.name} ({entry.repo})'
    if entry.frames_video:
        decoded = store.video(frames[0].blob, f'{where} {entry.frames_video}')
        if len(decoded) != count:
            raise BuildError(f'{where}: {entry.frames_video} decodes to {len(decoded)} frames for '
                             f'{count} masks')
        shape = decoded[0].shape
    else:
        shape = decode(store.repo.read(frames[0].blob), f'{where} {frames[0].source}').shape
    if tuple(shape[:2]) != tuple(mask_shape[:2]):
        raise BuildError(f'{where}: frames are {shape[1]}×{shape[0]}, masks {mask_shape[1]}×{mask_shape[0]}')


def vos_tracks(entry: VosEntry, pool: RepositoryPool, heldout: Sequence[str]) -> SceneTracks:
    """Check a sequence and cut one track per object (objects with < 30 usable frames are skipped)."""
    where = f'vos {entry.name} ({entry.repo})'
    if not entry.usable:
        raise BuildError(f'{where}: the catalogue marks its masks unusable as boxes '
                         f'(track_usable_as_is: false): {entry.quality}')
    repo = open_exact(pool, entry.repo, entry.commit, where)
    masks, frames = list_masks_and_frames(entry, repo)
    sizes = {f.blob: f.size for f in masks}
    if not entry.frames_video:
        sizes.update({f.blob: f.size for f in repo.list_folder(entry.frames_dir)})
    check_blobs(frames, sizes, heldout, where)
    scene = SceneTracks([], {}, FrameStore(repo))
    boxes: Dict[int, List[Optional[Box]]] = {i: [] for i in entry.object_ids}
    for mask_file in masks:
        mask = read_mask(repo.read(mask_file.blob), f'{where} {mask_file.name}')
        if mask_file is masks[0]:
            _check_frame_size(entry, scene.store, frames, len(masks), mask.shape)
        height, width = mask.shape[:2]
        for object_id, box in mask_boxes(mask, entry.object_ids, entry.palette).items():
            boxes[object_id].append(None if box is None else
                                    usable_box(box, (width, height), f'{where} {mask_file.name}'))
    header = {'repo': entry.repo, 'commit': repo.commit, 'catalogue_commit': entry.commit,
              'frames_dir': entry.frames_dir or entry.frames_video, 'annotations_dir': entry.annotations_dir,
              'annotation': 'palette mask ids' if entry.palette else 'binary mask',
              'quality': entry.quality, 'licence': entry.licence}
    for object_id in entry.object_ids:
        scene.add(f'{entry.name}_{object_id}', frames, boxes[object_id], [()] * len(frames),
                  {**header, 'object_id': object_id})
    return scene
