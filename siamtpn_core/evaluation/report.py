"""Plots and tables of OPE results."""
import json
import os
from typing import Dict, List, Mapping, Sequence

import numpy as np

from .metrics import IOU_THRESHOLDS, OpeResult, PIXEL_THRESHOLDS


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def plot_curves(results: Mapping[str, OpeResult], path: str, title: str = '') -> None:
    """Success and precision plots, one line per tracker (or sequence), AUC / P@20 in the legend."""
    plt = _pyplot()
    figure, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5))
    for name, r in sorted(results.items(), key=lambda kv: -kv[1].auc):
        left.plot(IOU_THRESHOLDS, r.success_curve, label=f'{name} [{r.auc:.3f}]')
        right.plot(PIXEL_THRESHOLDS, r.precision_curve, label=f'{name} [{r.precision_20:.3f}]')
    left.set(xlabel='overlap threshold (IoU)', ylabel='success rate', title='Success plot (AUC)',
             xlim=(0, 1), ylim=(0, 1.02))
    right.set(xlabel='location error threshold (px)', ylabel='precision', title='Precision plot (@20 px)',
              xlim=(0, 50), ylim=(0, 1.02))
    for axis in (left, right):
        axis.grid(True, alpha=0.3)
        axis.legend(loc='lower left' if axis is left else 'lower right', fontsize=8)
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def plot_iou_over_time(series: Mapping[str, Sequence[float]], path: str, title: str = '') -> None:
    """Plot the IoU per frame of one or more trackers on one sequence."""
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(10, 3.5))
    for name, values in series.items():
        axis.plot(np.arange(len(values)), values, label=name, linewidth=1)
    axis.set(xlabel='frame', ylabel='IoU', ylim=(0, 1.02), title=title or 'IoU over time')
    axis.grid(True, alpha=0.3)
    axis.legend(loc='lower left', fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def format_table(rows: List[Dict[str, object]], columns: Sequence[str]) -> str:
    """Format `rows` as a Markdown table (floats with 3 decimals)."""
    def cell(value: object) -> str:
        return f'{value:.3f}' if isinstance(value, float) else str(value)
    lines = ['| ' + ' | '.join(columns) + ' |', '|' + '|'.join('---' for _ in columns) + '|']
    lines += ['| ' + ' | '.join(cell(row.get(c, '')) for c in columns) + ' |' for row in rows]
    return '\n'.join(lines)


def write_json(path: str, payload: object) -> None:
    """Write JSON, creating the folder."""
    os.makedirs(os.path.dirname(path) or '.', exist_ok=True)
    with open(path, 'w') as handle:
        json.dump(payload, handle, indent=2, default=float)
