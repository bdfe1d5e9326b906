"""Re-estimating the head's BatchNorm statistics on the data the tracker will meet.

During training the correlation head normalises with the statistics of each mixed batch (real and
procedural pairs); its running averages are a blend of both. On real video that blend shifts the
box tower's features and the boxes come out small (measured: ~15 % too small, compounding frame to
frame). Re-estimating the statistics on real pairs alone, with the weights fixed, removes most of it.
"""
from typing import List

import torch
from torch import nn
from tqdm import tqdm

from .pairs import collate
from .sampling import PairDataset


def head_norms(model: nn.Module) -> List[nn.BatchNorm2d]:
    """List the BatchNorms that train (outside the backbone, whose statistics stay frozen)."""
    return [m for name, m in model.named_modules()
            if isinstance(m, nn.BatchNorm2d) and not name.startswith('backbone.')]


def recalibrate_batchnorm(model: nn.Module, pairs: PairDataset, batch_size: int = 32,
                          progress: bool = True) -> int:
    """Replace the running statistics of `head_norms` by their exact average over `pairs`.

    Only statistics change (no gradient, no weight update). Returns the number of pairs used.
    """
    norms = head_norms(model)
    saved = [m.momentum for m in norms]
    model.eval()
    for norm in norms:
        norm.reset_running_stats()
        norm.momentum = None  # a cumulative average over every batch, not an exponential one
        norm.train()
    used = 0
    try:
        with torch.no_grad():
            starts = range(0, len(pairs), batch_size)
            for start in tqdm(starts, desc='BatchNorm statistics', unit='batch', disable=not progress):
                batch = collate([pairs[i] for i in range(start, min(len(pairs), start + batch_size))])
                model(batch['template'], batch['search'])
                used += len(batch['template'])
    finally:
        for norm, momentum in zip(norms, saved):
            norm.momentum = momentum
        model.eval()
    return used
