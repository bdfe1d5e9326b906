"""Build the training data of the catalogue: jobs (one track or one still set) run in worker processes."""
import json
import os
from dataclasses import asdict, dataclass
from typing import Collection, Dict, FrozenSet, List, Optional, Sequence, Union

from .catalogue import Catalogue, MotEntry, StillSet, TrackEntry, VosEntry
from .git_objects import BuildError, RepositoryPool
from .mot import mot_tracks
from .stills import list_images, write_still_set
from .tracks import collect_track, write_training_track, write_validation_track
from .video_tracks import scene_of, SceneTracks, write_video_training_track, write_video_validation_track
from .vos import vos_tracks

# Catalogue tracks never trained on: with ../shared/data/sequences they are the validation set.
VALIDATION_TRACKS = ('otb100_carscale', 'otb100_ironman', 'otb100_surfer', 'otb100_dog', 'otb100_bolt2',
                     'otb100_mountainbike', 'otb100_suv', 'vot2016_book', 'vot2016_car1', 'other_bicycle',
                     'vot2016_traffic', 'dtb70_animal3')
# Tracks of vos.json and mot.json written to validation/ at native resolution. No track of their scenes
# is trained on: bmx-trees (a rider and bike, 65-193 px wide, passing behind trees) and KITTI 0000 (its
# 5 usable identities would be 0.3 % of the new tracks' frames; the van, id 0, is its longest vehicle:
# 154 frames, 39 of them largely occluded, from a moving car).
VALIDATION_VIDEO_TRACKS = ('davis_bmx_trees_1', 'kitti0000_id0')
KINDS = ('tracks', 'stills', 'vos', 'mot')


@dataclass(frozen=True)
class Job:
    """One unit of work: a track (training or validation) or a still set."""

    kind: str            # 'track', 'validation', 'stills', 'vos' or 'mot' (a scene: one track per target)
    name: str
    track: Optional[TrackEntry] = None
    still_set: Optional[StillSet] = None
    skip_blobs: FrozenSet[str] = frozenset()
    scene: Optional[Union[VosEntry, MotEntry]] = None
    validation: FrozenSet[str] = frozenset()


@dataclass
class JobResult:
    """What a job wrote, or why it was refused."""

    kind: str            # also 'excluded' (a scene of a validation track) and 'skipped' (too few frames)
    name: str
    written: int = 0
    refused: str = ''
    details: Optional[Dict] = None


def plan_jobs(catalogue: Catalogue, mirrors: str, validation: Sequence[str], kinds: Collection[str] = KINDS,
              video_validation: Sequence[str] = ()) -> List[Job]:
    """Jobs for every track, set and scene; a still set's duplicate images of earlier sets are left to those.

    `video_validation` names tracks of vos.json / mot.json to hold out: every track of their scenes is left
    out of training.
    """
    for name in validation:
        catalogue.track(name)
    scenes = {entry.name for entry in catalogue.vos + catalogue.mot}
    for name in video_validation:
        if scenes and scene_of(name) not in scenes:   # a catalogue without vos/mot has nothing to hold out
            raise BuildError(f'no vos or mot sequence {scene_of(name)!r} for the validation track {name!r}')
    jobs = []
    if 'tracks' in kinds:
        jobs += [Job('validation' if t.name in validation else 'track', t.name, track=t)
                 for t in catalogue.tracks]
    for kind, entries in (('vos', catalogue.vos), ('mot', catalogue.mot)):
        if kind in kinds:
            jobs += [Job(kind, e.name, scene=e, validation=frozenset(
                v for v in video_validation if scene_of(v) == e.name)) for e in entries]
    if 'stills' in kinds:
        jobs += _still_jobs(catalogue, mirrors)
    return jobs


def _still_jobs(catalogue: Catalogue, mirrors: str) -> List[Job]:
    pool, claimed, jobs = RepositoryPool(mirrors), set(), []
    for still_set in catalogue.stills:
        try:
            repository = pool.get(still_set.repo, still_set.commit)
            blobs = {image.file.blob for image in list_images(still_set, repository)}
        except BuildError:
            blobs = set()   # the job itself reports why
        jobs.append(Job('stills', still_set.name, still_set=still_set, skip_blobs=frozenset(claimed)))
        claimed |= blobs
    pool.close()
    return jobs


def run_job(job: Job, mirrors: str, out: str, heldout: FrozenSet[str]) -> List[JobResult]:
    """Run one job in this process; a BuildError refuses the whole entry (or scene) with its message."""
    pool = RepositoryPool(mirrors)
    try:
        if job.kind == 'stills':
            report = write_still_set(job.still_set, pool.get(job.still_set.repo, job.still_set.commit),
                                     os.path.join(out, 'stills', job.name), set(heldout), set(job.skip_blobs))
            return [JobResult(job.kind, job.name, report.objects, details=asdict(report))]
        if job.kind in ('vos', 'mot'):
            read = vos_tracks if job.kind == 'vos' else mot_tracks
            return write_scene(read(job.scene, pool, heldout), job.validation, out)
        source = collect_track(job.track, pool, heldout)
        if job.kind == 'validation':
            written = write_validation_track(source, pool, os.path.join(out, 'validation', job.name))
        else:
            written = write_training_track(source, pool, os.path.join(out, 'tracks', job.name))
        return [JobResult(job.kind, job.name, written)]
    except BuildError as exc:
        return [JobResult('track' if job.kind in ('vos', 'mot') else job.kind, job.name, refused=str(exc))]
    finally:
        pool.close()


def write_scene(scene: SceneTracks, validation: FrozenSet[str], out: str) -> List[JobResult]:
    """Write a scene's tracks; with a validation track among them, only that one (to validation/)."""
    names = {t.name for t in scene.tracks}
    missing = sorted(validation - names)
    if missing:
        why = scene.skipped.get(missing[0], 'no such target')
        raise BuildError(f'validation track {missing[0]} is not among the usable tracks '
                         f'({", ".join(sorted(names)) or "none"}): {why}')
    results = [JobResult('skipped', name, details={'reason': why}) for name, why in scene.skipped.items()]
    for track in scene.tracks:
        if track.name in validation:
            folder = os.path.join(out, 'validation', track.name)
            written = write_video_validation_track(track, scene.store, folder)
            results.append(JobResult('validation', track.name, written))
        elif validation:
            results.append(JobResult('excluded', track.name, details={
                'reason': f'same scene as the validation track {", ".join(sorted(validation))}'}))
        else:
            folder = os.path.join(out, 'tracks', track.name)
            written = write_video_training_track(track, scene.store, folder)
            results.append(JobResult('track', track.name, written))
    return results


def write_listing(out: str, results: Sequence[JobResult]) -> None:
    """`tracks/list.txt` (the GOT-10k reader's list) and `build_report.json`, merged with an earlier build's.

    A build of some kinds (`--only vos`) into a folder keeps the tracks and reports of the other kinds; a
    track this build refused, held out or excluded leaves the list.
    """
    listing = os.path.join(out, 'tracks', 'list.txt')
    ours, refused = {r.name for r in results}, {r.name for r in results if r.refused}
    tracks = sorted({n for n in _read_lines(listing) if n not in ours and scene_of(n) not in refused}
                    | {r.name for r in results if r.kind == 'track' and not r.refused})
    if tracks:
        os.makedirs(os.path.join(out, 'tracks'), exist_ok=True)
        with open(listing, 'w') as handle:
            handle.write('\n'.join(tracks) + '\n')
    os.makedirs(out, exist_ok=True)
    report_path = os.path.join(out, 'build_report.json')
    kept = [r for r in _read_report(report_path) if r.get('name') not in ours]
    with open(report_path, 'w') as handle:
        json.dump(kept + [asdict(r) for r in results], handle, indent=1)


def _read_lines(path: str) -> List[str]:
    if not os.path.isfile(path):
        return []
    with open(path) as handle:
        return [line.strip() for line in handle if line.strip()]


def _read_report(path: str) -> List[Dict]:
    try:
        with open(path) as handle:
            records = json.load(handle)
    except (OSError, ValueError):
        return []
    return records if isinstance(records, list) else []
