"""Build the training data from the catalogue and a folder of the repositories' mirrors or clones.

`build_training_data --catalogue ../shared/data/catalogue --mirrors MIRRORS --out ~/siamtpn_data`

Writes, outside the repository: `tracks/` (GOT-10k layout, a crop cache: target-centred crops at the
training scale), `validation/` (the held-out tracks at native resolution, the evaluation layout),
`stills/` (object crops with their same-class distractors) and `build_report.json` (every entry's
count or the reason it was refused). vos.json and mot.json give one track per object or identity
(`davis_<sequence>_<id>`, `mot17_02_id<N>`, `kitti0000_id<N>`, `detrac20011_id<N>`) beside the
single-object ones. Frames and annotations are read from git objects; nothing is fetched. An entry
that cannot be built (missing mirror, commit or path, a frame count that does not match the ground
truth, a box outside the image, a frame held out for evaluation) is refused with the reason and the
exit status is 1. Building some kinds (`--only`) into a folder keeps the other kinds' tracks there.
"""
import argparse
import contextlib
import multiprocessing
import sys
from functools import partial
from typing import Optional, Sequence

from tqdm import tqdm

from ..data_building.builder import (JobResult, KINDS, plan_jobs, run_job, VALIDATION_TRACKS,
                                     VALIDATION_VIDEO_TRACKS, write_listing)
from ..data_building.catalogue import load_catalogue
from ..data_building.git_objects import BuildError


def build_parser() -> argparse.ArgumentParser:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--catalogue', required=True, help='folder with sot.json, stills.json, heldout_blobs.txt')
    p.add_argument('--mirrors', required=True, help='folder of bare mirrors or clones (owner+name/repo, '
                                                    'owner/name or name)')
    p.add_argument('--out', required=True, help='output folder (outside the repository)')
    p.add_argument('--validation', default=','.join(VALIDATION_TRACKS),
                   help='comma-separated catalogue tracks to hold out as the validation set')
    p.add_argument('--validation-video', default=','.join(VALIDATION_VIDEO_TRACKS),
                   help='comma-separated vos/mot tracks to hold out (no track of their scenes is trained on)')
    p.add_argument('--only', choices=KINDS, help='build only the single-object tracks (sot.json), the '
                                                 'stills, the vos.json or the mot.json sequences')
    p.add_argument('--workers', type=int, default=2, help='worker processes')
    return p


def summarise(results: Sequence[JobResult]) -> str:
    """One line per kind and one per refused entry."""
    lines = []
    for kind in ('track', 'validation', 'stills'):
        done = [r for r in results if r.kind == kind and not r.refused]
        if done or any(r.kind == kind for r in results):
            unit = 'objects' if kind == 'stills' else 'frames'
            lines.append(f'{kind}: {len(done)} built, {sum(r.written for r in done)} {unit}')
    for r in results:
        if r.refused:
            lines.append(f'REFUSED {r.kind} {r.name}: {r.refused}')
        elif r.kind in ('excluded', 'skipped'):
            lines.append(f'{r.kind} {r.name}: {r.details["reason"]}')
        for reason, examples in ((r.details or {}).get('refused') or {}).items():
            lines.append(f'  {r.name}: {len(examples)} refused ({reason}), e.g. {examples[0]}')
    return '\n'.join(lines)


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of `build_training_data`."""
    args = build_parser().parse_args(argv)
    try:
        catalogue = load_catalogue(args.catalogue)
        validation = [v for v in args.validation.split(',') if v]
        video_validation = [v for v in args.validation_video.split(',') if v]
        jobs = plan_jobs(catalogue, args.mirrors, validation, [args.only] if args.only else KINDS,
                         video_validation)
    except BuildError as exc:
        print(f'build_training_data: {exc}', file=sys.stderr)
        return 2
    work = partial(run_job, mirrors=args.mirrors, out=args.out, heldout=catalogue.heldout_blobs)
    results = []
    with contextlib.ExitStack() as stack:
        bar = stack.enter_context(tqdm(total=len(jobs), desc='building', unit='entry'))
        if args.workers > 1:
            pool = stack.enter_context(multiprocessing.get_context('spawn').Pool(args.workers))
            done = pool.imap_unordered(work, jobs)
        else:
            done = map(work, jobs)
        for job_results in done:
            results += job_results
            result = job_results[0]
            bar.set_postfix_str(f'{result.name}: {result.refused and "refused" or result.written}')
            bar.update()
    results.sort(key=lambda r: (r.kind, r.name))
    write_listing(args.out, results)
    print(summarise(results))
    return 1 if any(r.refused for r in results) else 0


if __name__ == '__main__':
    sys.exit(main())
