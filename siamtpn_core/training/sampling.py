"""A map-style dataset of training pairs drawn from mixed sources, deterministic per (seed, epoch, index)."""
import logging
from typing import Dict, Sequence, Set

import numpy as np
import torch

from .datasets import DatasetEntryError, PairSource
from .pairs import PairProcessor

LOG = logging.getLogger('siamtpn_core.training')


class PairDataset(torch.utils.data.Dataset):
    """`pairs_per_epoch` samples; item i of epoch e is the same on every run, rank and worker count."""

    def __init__(self, sources: Sequence[PairSource], ratios: Sequence[float], processor: PairProcessor,
                 pairs_per_epoch: int, seed: int = 0, max_attempts: int = 200) -> None:
        if len(sources) != len(ratios) or not sources:
            raise ValueError('give one ratio per source, and at least one source')
        weights = np.asarray(ratios, dtype=np.float64)
        if (weights < 0).any() or weights.sum() <= 0:
            raise ValueError('dataset ratios must be non-negative and not all zero')
        self.sources = list(sources)
        self.probabilities = weights / weights.sum()
        self.processor = processor
        self.pairs_per_epoch = pairs_per_epoch
        self.seed = seed
        self.epoch = 0
        self.max_attempts = max_attempts
        self._reported: Set[str] = set()

    def set_epoch(self, epoch: int) -> None:
        """Select the epoch whose pairs `__getitem__` returns."""
        self.epoch = epoch

    def __len__(self) -> int:
        return self.pairs_per_epoch

    def __getitem__(self, index: int) -> Dict[str, torch.Tensor]:
        rng = np.random.default_rng([self.seed, self.epoch, index])
        for _ in range(self.max_attempts):
            source = self.sources[int(rng.choice(len(self.sources), p=self.probabilities))]
            try:
                pair = source.sample_pair(rng)
            except DatasetEntryError as exc:
                self._report(str(exc))
                continue
            if pair is None:
                continue
            sample = self.processor(pair, rng)
            if sample is not None:
                return sample
        raise RuntimeError(f'no usable training pair in {self.max_attempts} draws (epoch {self.epoch}, '
                           f'item {index}): check the datasets')

    def _report(self, message: str) -> None:
        if message not in self._reported:
            self._reported.add(message)
            LOG.warning('skipping a corrupt dataset entry: %s', message)
