#!/usr/bin/env python3
"""Draw the documentation's pictures from measured figures; nothing is measured or computed here.

.venv/bin/python scripts/make_doc_figures.py [--out docs/figures]

Reads `docs/figures/data.json` (figures as measured, each with its CPU and date; the docs' tables are
checked against it by test/test_docs.py) and the shipped model's record
(`siamtpn_core/data/siamtpn_default.json`: losses per epoch and each checkpoint's validation), and writes:

- closed_loop.png: the nodes of the closed loop and the topics between them (a diagram, no data);
- accuracy_vs_fps.png: 4-start mean AUC against FPS on one core, every tracker from one compare_trackers
  run (`--accuracy-from SIX_SUMMARY HELD_OUT_SUMMARY` writes those figures into data.json first);
- per_sequence_auc.png: AUC per sequence, the shipped model beside the previous one and NanoTrack v2;
- training_curves.png: loss per epoch of both training runs and the validation AUC of their checkpoints;
- experiments.png: held-out against six-shared AUC of the runs that did not ship;
- speed.png: FPS per backend and precision on each kind of CPU measured.
"""
import argparse
import itertools
import json
import pathlib
from typing import Dict, List

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402 (after the backend is chosen)
from matplotlib.patches import FancyBboxPatch  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = ROOT / 'docs' / 'figures' / 'data.json'
RECORD = ROOT / 'siamtpn_core' / 'data' / 'siamtpn_default.json'
FIGURES = ('closed_loop', 'accuracy_vs_fps', 'per_sequence_auc', 'training_curves', 'experiments', 'speed')
# PNG metadata without the library's version, so a rerun with the same data gives the same file.
METADATA = {'Software': None}


def _save(figure, out: pathlib.Path, name: str) -> pathlib.Path:
    path = out / f'{name}.png'
    figure.savefig(path, dpi=110, metadata=METADATA, bbox_inches='tight')
    plt.close(figure)
    return path


def closed_loop(data: dict, record: dict, out: pathlib.Path) -> pathlib.Path:
    """Draw the loop: camera, tracker, controller, head, and the operator's way in."""
    figure, axes = plt.subplots(figsize=(9.5, 3.6))
    axes.set_xlim(0, 10)
    axes.set_ylim(0, 4)
    axes.axis('off')
    boxes = {
        'camera': (0.2, 2.3, 'camera\n(ptz_sim_node, a driver\nor a recording)'),
        'tracker': (3.6, 2.3, 'tracker_node\n(SiamTPN on a CPU)'),
        'controller': (7.0, 2.3, 'ptz_controller_node\n(PID + feed-forward)'),
        'head': (7.0, 0.2, 'PTZ head\n(ptz_sim_node, or a bridge:\nMAVLink gimbal, ONVIF camera)'),
        'operator': (3.6, 0.2, 'operator\n(operator_console, ros2 param,\nDetection2D on ~/init)'),
    }
    for x, y, text in boxes.values():
        axes.add_patch(FancyBboxPatch((x, y), 2.6, 1.3, boxstyle='round,pad=0.05', facecolor='#e8f0fb',
                                      edgecolor='#2b5797'))
        axes.text(x + 1.3, y + 0.65, text, ha='center', va='center', fontsize=8.5)

    def arrow(start, end, label, at, colour='#333333', style='-'):
        axes.annotate('', xy=end, xytext=start,
                      arrowprops=dict(arrowstyle='->', color=colour, lw=1.4, linestyle=style))
        axes.text(at[0], at[1], label, ha='center', va='center', fontsize=7.5, family='monospace',
                  bbox=dict(facecolor='white', edgecolor='none', pad=1.0))
    arrow((2.85, 2.95), (3.55, 2.95), '/camera/image_raw', (3.2, 3.85))
    arrow((6.25, 2.95), (6.95, 2.95), '~/detection\n~/state', (6.6, 3.85))
    arrow((7.9, 2.25), (7.9, 1.55), '~/cmd', (7.45, 1.9))
    arrow((9.0, 1.55), (9.0, 2.25), '/joint_states', (9.55, 1.9))
    arrow((4.9, 1.55), (4.9, 2.25), 'target_box, ~/init, ~/stop', (4.9, 1.9))
    axes.annotate('', xy=(1.5, 2.25), xytext=(6.95, 0.6),
                  arrowprops=dict(arrowstyle='->', color='#999999', lw=1.0, linestyle='dashed',
                                  connectionstyle='arc3,rad=-0.3'))
    axes.text(1.5, 1.2, 'the head turns\nand zooms the camera', ha='center', fontsize=7.5, color='#666666')
    return _save(figure, out, 'closed_loop')


def accuracy_vs_fps(data: dict, record: dict, out: pathlib.Path) -> pathlib.Path:
    """4-start mean AUC against FPS on one core, six shared and held-out sequences, all from one run."""
    section = data['accuracy_vs_fps']
    colours = ['#2b5797', '#00a3a3', '#d24726', '#5c8a2d', '#7a3e9d']
    figure, panels = plt.subplots(1, 2, figsize=(9, 3.8), sharey=True)
    for axes, (part, title) in zip(panels, (('six', 'six shared sequences'),
                                            ('held_out', f"{section['held_out_count']} held-out tracks"))):
        for colour, point in zip(itertools.cycle(colours), section['points']):
            axes.scatter(point['fps'], point[part], s=70, color=colour, label=point['tracker'], zorder=3)
            axes.annotate(f"{point[part]:.3f}", (point['fps'], point[part]), textcoords='offset points',
                          xytext=(6, -11), fontsize=7.5)
        axes.axvline(60, color='#999999', linestyle='--', linewidth=1)
        axes.text(61, 0.05, "the default's 60 FPS bound", fontsize=7, color='#666666', rotation=90)
        axes.set_title(title, fontsize=9)
        axes.set_xlabel(f"frames per second, one core, {section['cpu']}")
        axes.set_xlim(0, max(p['fps'] for p in section['points']) * 1.15)
        axes.set_ylim(0, 0.85)
        axes.grid(alpha=0.3)
    panels[0].set_ylabel('success AUC, mean over 4 starts')
    panels[1].legend(fontsize=7.5, loc='lower right')
    figure.suptitle(f"Accuracy against speed ({section['measured']})", fontsize=9)
    return _save(figure, out, 'accuracy_vs_fps')


def accuracy_points(six: dict, held_out: dict, names: Dict[str, str]) -> List[dict]:
    """Points for accuracy_vs_fps from two compare_trackers summaries (six shared, held out).

    FPS is the mean of the tracker's two FPS figures as compare_trackers measured them (one thread).
    """
    points = []
    for tracker, label in names.items():
        rows = [next(r for r in summary['overall'] if r['tracker'] == tracker) for summary in (six, held_out)]
        points.append({'tracker': label, 'six': round(rows[0]['auc_starts'], 3),
                       'held_out': round(rows[1]['auc_starts'], 3),
                       'fps': round((rows[0]['fps'] + rows[1]['fps']) / 2)})
    return points


def per_sequence_auc(data: dict, record: dict, out: pathlib.Path) -> pathlib.Path:
    """AUC per sequence, one bar per series, the six shared sequences then the held-out tracks."""
    section = data['per_sequence_auc']
    sequences: List[str] = section['six'] + section['held_out']
    series: Dict[str, Dict[str, float]] = section['series']
    figure, axes = plt.subplots(figsize=(11, 4.2))
    width = 0.8 / len(series)
    colours = ['#2b5797', '#7ea6d8', '#b9b9b9', '#d24726']
    for index, (name, values) in enumerate(series.items()):
        xs = [i + (index - (len(series) - 1) / 2) * width for i in range(len(sequences))]
        axes.bar(xs, [values[s] for s in sequences], width, label=name, color=colours[index % len(colours)])
    axes.axvline(len(section['six']) - 0.5, color='#333333', lw=0.8, linestyle='dashed')
    axes.text(len(section['six']) / 2 - 0.5, 0.97, 'six shared sequences', ha='center', fontsize=8)
    axes.text(len(section['six']) + len(section['held_out']) / 2 - 0.5, 0.97, '11 held-out tracks',
              ha='center', fontsize=8)
    axes.set_xticks(range(len(sequences)))
    axes.set_xticklabels(sequences, rotation=40, ha='right', fontsize=8)
    axes.set_ylabel('success AUC')
    axes.set_ylim(0, 1.02)
    axes.grid(axis='y', alpha=0.3)
    axes.legend(fontsize=7.5, loc='upper center', bbox_to_anchor=(0.5, -0.32), ncol=2)
    return _save(figure, out, 'per_sequence_auc')


def _validation(run: dict, part: str):
    points = []
    for key, modes in run['validation_by_checkpoint'].items():
        score = modes.get('robust', {}).get(part)
        if score is not None:
            epoch, weights = key.split(':')
            points.append((int(epoch), weights, score['auc']))
    return sorted(points)


def training_curves(data: dict, record: dict, out: pathlib.Path) -> pathlib.Path:
    """Loss per epoch of run 1 and run 2 (run 2 after run 1), and the AUC of each scored checkpoint."""
    first = record['fine_tuned_from']
    start = len(first['per_epoch_loss'])
    runs = [('run 1 (previous default model)', first, 0), ('run 2 (shipped, from run 1)', record, start)]
    figure, (loss_axes, auc_axes) = plt.subplots(1, 2, figsize=(11, 4))
    for (name, run, offset), colour in zip(runs, ('#7ea6d8', '#2b5797')):
        losses = sorted((int(epoch), value) for epoch, value in run['per_epoch_loss'].items())
        loss_axes.plot([offset + e for e, _ in losses], [v for _, v in losses], marker='o', color=colour,
                       label=name)
    parts = {'sequences': ('six shared', '#2b5797'), 'validation': ('11 held out', '#d24726'),
             'all': ('all 17', '#5c8a2d')}
    for part, (label, colour) in parts.items():
        for weights, marker, fill in (('last', 'o', colour), ('ema', 's', 'none')):
            for index, (_, run, offset) in enumerate(runs):
                points = [(offset + e, auc) for e, kind, auc in _validation(run, part) if kind == weights]
                if not points:
                    continue
                kind = 'own weights' if weights == 'last' else 'EMA'
                axes_label = f'{label}, {kind}' if index == 0 else None
                auc_axes.plot([p[0] for p in points], [p[1] for p in points], marker=marker, color=colour,
                              markerfacecolor=fill, linestyle='-' if weights == 'last' else 'none',
                              label=axes_label)
    for axes in (loss_axes, auc_axes):
        axes.axvline(start + 0.5, color='#999999', lw=0.8, linestyle='dashed')
        axes.grid(alpha=0.3)
    loss_axes.set_xlabel(f'epoch (run 1: 1-{start}; run 2 from {start + 1})')
    loss_axes.set_ylabel('mean training loss per epoch')
    loss_axes.legend(fontsize=7.5)
    auc_axes.set_xlabel('epoch of the checkpoint scored (run 2 after the dashed line)')
    auc_axes.set_ylabel('robust-mode mean AUC')
    auc_axes.legend(fontsize=7, loc='lower right')
    return _save(figure, out, 'training_curves')


def experiments(data: dict, record: dict, out: pathlib.Path) -> pathlib.Path:
    """Held-out against six-shared AUC of every checkpoint of the runs that did not ship."""
    section = data['experiments']
    figure, axes = plt.subplots(figsize=(7, 4.5))
    markers = ['o', 's', '^', 'D', 'v', 'P', 'X']
    for index, (run, rows) in enumerate(section['runs'].items()):
        axes.scatter([r['six'] for r in rows], [r['held_out'] for r in rows], marker=markers[index % 7],
                     s=40, alpha=0.8, label=run.replace('_', ' '))
    shipped = section['shipped']
    axes.scatter([shipped['six']], [shipped['held_out']], marker='*', s=260, color='#d24726', zorder=4,
                 label=f"shipped model ({shipped['six']:.3f} / {shipped['held_out']:.3f})")
    axes.axvline(shipped['six'], color='#d24726', lw=0.6, linestyle='dashed')
    axes.axhline(shipped['held_out'], color='#d24726', lw=0.6, linestyle='dashed')
    axes.set_xlabel('mean AUC, six shared sequences')
    axes.set_ylabel('mean AUC, 11 held-out tracks')
    axes.grid(alpha=0.3)
    axes.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.01, 1.0))
    axes.set_title('Runs that did not ship (robust, openvino fp32, one thread, AMD EPYC)', fontsize=9.5)
    return _save(figure, out, 'experiments')


def speed(data: dict, record: dict, out: pathlib.Path) -> pathlib.Path:
    """FPS per backend and precision, one group of bars per CPU kind."""
    kinds = {name: values for name, values in data['speed'].items() if name != 'about'}
    configurations = []
    for values in kinds.values():
        configurations += [c for c in values if c not in configurations]
    figure, axes = plt.subplots(figsize=(9, 4))
    width = 0.8 / len(kinds)
    for index, (kind, values) in enumerate(kinds.items()):
        xs = [i + (index - (len(kinds) - 1) / 2) * width for i, c in enumerate(configurations) if c in values]
        ys = [values[c] for c in configurations if c in values]
        bars = axes.bar(xs, ys, width, label=kind)
        axes.bar_label(bars, labels=[f'{y:g}' for y in ys], fontsize=7)
    axes.set_xticks(range(len(configurations)))
    axes.set_xticklabels(configurations, rotation=25, ha='right', fontsize=8)
    axes.set_ylabel('FPS of one track(), one core, 256 px')
    axes.grid(axis='y', alpha=0.3)
    axes.legend(fontsize=8)
    return _save(figure, out, 'speed')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', default=str(ROOT / 'docs' / 'figures'), help='folder for the PNG files')
    parser.add_argument('--accuracy-from', nargs=2, metavar=('SIX', 'HELD_OUT'),
                        help="two compare_trackers summary.json files whose figures replace data.json's "
                             "accuracy_vs_fps points (labels from --label TRACKER=LABEL)")
    parser.add_argument('--label', nargs='+', default=[], metavar='TRACKER=LABEL')
    parser.add_argument('--data', default=str(DATA), help='the measured figures (read, and written by '
                                                          '--accuracy-from)')
    args = parser.parse_args()
    if args.accuracy_from and not args.label:
        parser.error('--accuracy-from needs --label TRACKER=LABEL for each tracker to draw')
    out, data_path = pathlib.Path(args.out), pathlib.Path(args.data)
    out.mkdir(parents=True, exist_ok=True)
    data = json.loads(data_path.read_text())
    if args.accuracy_from:
        six, held_out = (json.loads(pathlib.Path(p).read_text()) for p in args.accuracy_from)
        names = dict(item.split('=', 1) for item in args.label)
        data['accuracy_vs_fps']['points'] = accuracy_points(six, held_out, names)
        data_path.write_text(json.dumps(data, indent=1, ensure_ascii=False) + '\n')
    record = json.loads(RECORD.read_text())
    for name in FIGURES:
        print(globals()[name](data, record, out))


if __name__ == '__main__':
    main()
