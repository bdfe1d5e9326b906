#!/usr/bin/env python3
"""Write a shipped model's training record (siamtpn_default.json, siamtpn_fast.json) from its run.

.venv/bin/python scripts/write_model_record.py --run RUN --data ~/siamtpn_data --command "..." \
    --validation RUN/validation.json --chosen 9:ema --compare OUT/summary.json [OUT2/summary.json] \
    --output siamtpn_core/data/siamtpn_default.json [--clips ~/siamtpn_clips] [--parent OLD_RECORD.json]

A fine-tuned model (`train --init-weights`) names its parent's record with `--parent` (kept whole under
`fine_tuned_from`); `--clips` adds a `pseudo_label_clips` folder's totals to `trained_on`.
"""
import argparse
import collections
import json
import os
import sys
from typing import Dict, Sequence

from siamtpn_core.backends.export.cache import file_digest


SOURCES = ('public copies of UAV123 (Mueller et al., ECCV 2016), UAVDT (Du et al., ECCV 2018), DTB70 '
           '(Li & Yeung, AAAI 2017), OTB-100 (Wu et al., TPAMI 2015), VOT2014-2017 and VOT-LT2019 (Kristan '
           'et al.), UAV20L; COCO (Lin et al., ECCV 2014) subsets, PennFudanPed, HRPlanesV2, DOTA examples '
           'and Roboflow community sets (see ../shared/data/catalogue/stills.json for each licence): '
           'research use')


def data_summary(data: str) -> Dict[str, object]:
    """Count per source of a build_training_data folder, from its build report."""
    with open(os.path.join(data, 'build_report.json')) as handle:
        report = json.load(handle)
    tracks = [r for r in report if r['kind'] == 'track' and not r['refused']]
    validation = [r for r in report if r['kind'] == 'validation' and not r['refused']]
    stills = [r for r in report if r['kind'] == 'stills' and not r['refused']]
    datasets = collections.Counter()
    for record in tracks:
        with open(os.path.join(data, 'tracks', record['name'], 'provenance.json')) as handle:
            datasets[json.load(handle)['repo']] += record['written']
    return {'tracks': {'count': len(tracks), 'frames': sum(r['written'] for r in tracks),
                       'names': sorted(r['name'] for r in tracks),
                       'frames_per_repository': dict(sorted(datasets.items()))},
            'validation_tracks_held_out': {'count': len(validation),
                                           'frames': sum(r['written'] for r in validation),
                                           'names': sorted(r['name'] for r in validation)},
            'stills': {'sets': len(stills), 'objects': sum(r['written'] for r in stills),
                       'objects_per_set': {r['name']: r['written'] for r in stills}},
            'refused': [f'{r["kind"]} {r["name"]}: {r["refused"]}' for r in report if r['refused']]}


def clips_summary(clips: str) -> Dict[str, object]:
    """Totals and settings of a pseudo_label_clips folder, from its report."""
    with open(os.path.join(clips, 'pseudo_label_report.json')) as handle:
        report = json.load(handle)
    kept = [c for c in report['clips'] if c['tracks']]
    return {'sources': "the clips of ../shared/data/catalogue/clips.json (each entry's own licence)",
            'teacher': 'NanoTrack v2 (../shared/peers/nanotrack_v2), forward-backward consistency',
            'totals': report['totals'], 'settings': report['settings'],
            'tracks_per_repository': dict(sorted(collections.Counter(
                c['repo'] for c in kept for _ in c['tracks']).items()))}


def architecture(config: Dict[str, object]) -> str:
    """Describe in words the network a recorded configuration builds."""
    widths = {(24, 48, 96, 192): '0.5x', (24, 116, 232, 464): '1.0x'}
    backbone = widths.get(tuple(config['stage_channels']), str(config['stage_channels']))
    return (f"SiamTPN (WACV 2022): ShuffleNetV2 {backbone} backbone (P3/P4/P5), TReFPN neck "
            f"C={config['width']}, {config['heads']} heads, {config['neck_blocks']} fusion block(s), "
            f"depthwise correlation, conv heads of {config['head_channels']} channels; template "
            f"{config['template_size']} px (factor {config.get('template_factor', 1.5)}), search "
            f"{config['search_size']} px (factor {config.get('search_factor', 5.0)})")


def means_only(scored: Dict[str, dict]) -> Dict[str, dict]:
    """{mode: {part: {auc, precision_20}}} without the per-sequence rows (and the scoring's settings)."""
    return {mode: parts if mode == 'settings' else
            {part: {k: v for k, v in value.items() if k != 'per_sequence'} for part, value in parts.items()}
            for mode, parts in scored.items()}


def main(argv: Sequence[str] = None) -> int:
    """Entry point."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--run', required=True)
    parser.add_argument('--data', required=True)
    parser.add_argument('--command', required=True)
    parser.add_argument('--validation', required=True)
    parser.add_argument('--chosen', required=True, help='EPOCH:VARIANT of validation.json that ships')
    parser.add_argument('--compare', nargs='*', default=[], help='compare_trackers summary.json files')
    parser.add_argument('--backbone', required=True)
    parser.add_argument('--clips', default='', help='a pseudo_label_clips output folder trained on too')
    parser.add_argument('--parent', default='', help="the record of the model it was fine-tuned from")
    parser.add_argument('--notes', default='')
    parser.add_argument('--output', required=True)
    args = parser.parse_args(argv)
    with open(os.path.join(args.run, 'train_summary.json')) as handle:
        summary = json.load(handle)
    with open(args.validation) as handle:
        validation = json.load(handle)
    comparisons = {}
    for path in args.compare:
        with open(path) as handle:
            comparisons[os.path.basename(os.path.dirname(path))] = json.load(handle)
    trained_on = data_summary(args.data)
    if args.clips:
        trained_on['pseudo_labelled_clips'] = clips_summary(args.clips)
    record = {
        'model': os.path.splitext(os.path.basename(args.output))[0] + '.pt',
        'architecture': architecture(summary['model']),
        'config': summary['model'],
        'command': args.command,
        'trained_on': trained_on,
        'never_trained_on': '../shared/data/sequences (six sequences) and the validation tracks above; no '
                            'frame whose blob id is in ../shared/data/catalogue/heldout_blobs.txt',
        'sources_and_licences': SOURCES,
        'backbone_init': {'file': os.path.basename(args.backbone), 'sha256': file_digest(args.backbone)},
        'epochs': summary['epochs_done'],
        'per_epoch_loss': summary['per_epoch_loss'],
        'chosen_weights': args.chosen,
        'validation_by_checkpoint': {key: means_only(scored) for key, scored in validation.items()},
        'validation_chosen_per_sequence': validation[args.chosen],
        'comparisons': comparisons,
        'notes': args.notes,
    }
    if args.parent:
        with open(args.parent) as handle:
            record['fine_tuned_from'] = json.load(handle)
    with open(args.output, 'w') as handle:
        json.dump(record, handle, indent=1)
    print(f'wrote {args.output}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
