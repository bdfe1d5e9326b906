"""The training loop: AdamW with step decay, gradient clipping, DDP, resumable checkpoints, logs."""
import csv
import glob
import json
import os
import re
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel
from torch.optim.swa_utils import AveragedModel
from tqdm import tqdm

from ..checkpoint import check_state_dict, load_state_dict, save_checkpoint
from ..models.config import SiamTPNConfig
from ..models.pretrained import load_backbone_weights
from ..models.siamtpn import SiamTPN
from .batchnorm import recalibrate_batchnorm
from .datasets import PairSource
from .losses import LossWeights, siamtpn_loss
from .pairs import PairProcessor, PairSettings, collate
from .sampling import PairDataset
from .teacher import NanoTrackTeacher

CHECKPOINT_PATTERN = 'SiamTPN_ep{epoch:04d}.pth.tar'
LOG_FIELDS = ('epoch', 'step', 'pairs', 'loss', 'cls', 'giou', 'l1', 'distill', 'lr', 'pairs_per_s',
              'elapsed_s')


@dataclass
class TrainSettings:
    """Optimisation settings; the defaults are the official recipe."""

    output_dir: str
    epochs: int = 100
    lr_drop_epoch: int = 90
    pairs_per_epoch: int = 60000
    batch_size: int = 32
    lr: float = 1e-4
    backbone_lr_scale: float = 0.1
    weight_decay: float = 1e-5
    grad_clip: float = 0.1
    freeze_stem: bool = True
    freeze_backbone_norm: bool = True
    seed: int = 0
    workers: int = 0
    threads: int = 1
    log_every: int = 10
    max_minutes: float = 0.0
    backbone_weights: str = ''
    # Fine-tuning: start from a tracker checkpoint's weights (the same network), with a fresh optimiser.
    init_weights: str = ''
    # Small data: the pretrained backbone stays fixed for the first epochs, then only its last
    # `backbone_trained_stages` stages (of 3) train, at lr * backbone_lr_scale.
    backbone_frozen_epochs: int = 0
    backbone_trained_stages: int = 3
    # An exponential moving average of the weights (0: none), kept beside them in every checkpoint.
    ema_decay: float = 0.0
    # Distillation: a NanoTrack v2 folder whose score maps the classifier also learns (loss_weights.distill).
    teacher_dir: str = ''
    loss_weights: LossWeights = field(default_factory=LossWeights)


def ema_with_warmup(decay: float):
    """Make an EMA step whose decay grows as (1 + n) / (10 + n) up to `decay` (n: updates so far).

    With a fixed decay of 0.999 a run of ~1,500 steps would keep a quarter of the initial weights in
    the average (0.999^1500); the warm-up forgets them within the first few hundred steps.
    """
    def average(averaged: torch.Tensor, current: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
        step = float(count)
        rate = min(decay, (1.0 + step) / (10.0 + step))
        return averaged * rate + current * (1.0 - rate)
    return average


def average_state_dicts(paths: Sequence[str]) -> Dict[str, torch.Tensor]:
    """Mean of the 'net' weights of several checkpoints (SWA over epochs; integer buffers from the last)."""
    states = [torch.load(path, map_location='cpu', weights_only=True)['net'] for path in paths]
    averaged = {}
    for key, value in states[-1].items():
        if value.is_floating_point():
            averaged[key] = sum(state[key] for state in states) / len(states)
        else:
            averaged[key] = value
    return averaged


def distributed_context() -> Dict[str, int]:
    """Rank and world size from torchrun's environment (1 process when absent)."""
    return {'rank': int(os.environ.get('RANK', 0)), 'world': int(os.environ.get('WORLD_SIZE', 1)),
            'local_rank': int(os.environ.get('LOCAL_RANK', 0))}


def latest_checkpoint(output_dir: str) -> Optional[str]:
    """Find the checkpoint of the highest epoch in `output_dir`/checkpoints, if any."""
    paths = glob.glob(os.path.join(output_dir, 'checkpoints', 'SiamTPN_ep*.pth.tar'))
    epochs = [(int(re.search(r'ep(\d+)', os.path.basename(p)).group(1)), p) for p in paths]
    return max(epochs)[1] if epochs else None


class Trainer:
    """Trains a SiamTPN network on pairs from `sources` mixed by `ratios`."""

    def __init__(self, model_config: SiamTPNConfig, settings: TrainSettings, sources: Sequence[PairSource],
                 ratios: Sequence[float], pair_settings: Optional[PairSettings] = None) -> None:
        self.settings = settings
        self.context = distributed_context()
        torch.set_num_threads(settings.threads)
        cuda = torch.cuda.is_available()
        self.device = torch.device(f'cuda:{self.context["local_rank"]}' if cuda else 'cpu')
        if self.context['world'] > 1 and not dist.is_initialized():
            dist.init_process_group('nccl' if self.device.type == 'cuda' else 'gloo')
        torch.manual_seed(settings.seed)
        self.model_config = model_config
        self.model = SiamTPN(model_config).to(self.device)
        if settings.backbone_weights:
            report = load_backbone_weights(self.model.backbone.body, settings.backbone_weights)
            if self.is_main:
                print(report.summary())
        if settings.init_weights:
            self._load_initial_weights(settings.init_weights)
        self._freeze()
        self._trainable = {n: p.requires_grad for n, p in self.model.named_parameters()}
        self.network: nn.Module = self.model
        self.ema: Optional[AveragedModel] = None
        if settings.ema_decay > 0:
            self.ema = AveragedModel(self.model, avg_fn=ema_with_warmup(settings.ema_decay),
                                     use_buffers=True)
        self.optimizer = torch.optim.AdamW(self._parameter_groups(), lr=settings.lr,
                                           weight_decay=settings.weight_decay)
        self.scheduler = torch.optim.lr_scheduler.StepLR(self.optimizer, settings.lr_drop_epoch, gamma=0.1)
        pair_settings = pair_settings or PairSettings.for_model(model_config)
        self.pair_settings = pair_settings
        teacher = NanoTrackTeacher(settings.teacher_dir) if settings.teacher_dir else None
        grid = model_config.feature_size(pair_settings.search_size)
        processor = PairProcessor(pair_settings, grid, teacher)
        self.dataset = PairDataset(sources, ratios, processor, settings.pairs_per_epoch, settings.seed)
        self.epoch = 0
        self.history: List[Dict[str, float]] = []

    @property
    def is_main(self) -> bool:
        """Rank 0 writes checkpoints, logs and plots."""
        return self.context['rank'] == 0

    def _freeze(self) -> None:
        unused = tuple(f'.{name}.' for name in self.model_config.unused_blocks)
        for name, parameter in self.model.named_parameters():
            if any(u in name for u in unused):
                parameter.requires_grad_(False)  # carried for checkpoint compatibility, never run
        if self.settings.freeze_stem:
            for parameter in self.model.backbone.body.conv1.parameters():
                parameter.requires_grad_(False)
        if self.settings.freeze_backbone_norm:
            for module in self._backbone_norms():
                for parameter in module.parameters():
                    parameter.requires_grad_(False)

    def _backbone_stages_for(self, epoch: int) -> int:
        """How many of the backbone's last stages train in `epoch` (1-based)."""
        if epoch <= self.settings.backbone_frozen_epochs:
            return 0
        return self.settings.backbone_trained_stages

    def _apply_schedule(self, epoch: int) -> None:
        """Set which backbone parameters train this epoch; (re)wrap the model for DDP when that changes.

        DDP fixes the set of parameters it reduces when it is built, so a change of the set needs a new
        wrapper. Frozen parameters keep no gradient, so AdamW leaves them (and their moments) alone.
        """
        stages = self._backbone_stages_for(epoch)
        trained = tuple(f'backbone.body.stage{i}.' for i in range(5 - stages, 5)) if stages else ()
        changed = False
        for name, parameter in self.model.named_parameters():
            wanted = self._trainable[name] and (not name.startswith('backbone.') or name.startswith(trained))
            if parameter.requires_grad != wanted:
                parameter.requires_grad_(wanted)
                parameter.grad = None
                changed = True
        if self.context['world'] > 1 and (changed or self.network is self.model):
            self.network = DistributedDataParallel(self.model)

    def _backbone_norms(self) -> List[nn.Module]:
        return [m for m in self.model.backbone.modules() if isinstance(m, nn.BatchNorm2d)]

    def _parameter_groups(self) -> List[Dict[str, Any]]:
        backbone, rest = [], []
        for name, parameter in self.model.named_parameters():
            if self._trainable[name]:
                (backbone if name.startswith('backbone.') else rest).append(parameter)
        backbone_lr = self.settings.lr * self.settings.backbone_lr_scale
        return [{'params': rest}, {'params': backbone, 'lr': backbone_lr}]

    def train(self) -> None:
        """Run epochs up to `settings.epochs` (or until `max_minutes`), checkpointing after each."""
        started = time.monotonic()
        while self.epoch < self.settings.epochs:
            self._train_epoch(self.epoch + 1)
            self.epoch += 1
            self.scheduler.step()
            self._sync_buffers()
            if self.is_main:
                self.save(os.path.join(self.settings.output_dir, 'checkpoints',
                                       CHECKPOINT_PATTERN.format(epoch=self.epoch)))
                self._write_logs()
            budget = self.settings.max_minutes * 60
            if budget and time.monotonic() - started > budget and self.epoch < self.settings.epochs:
                if self.is_main:
                    print(f'time budget of {self.settings.max_minutes} min reached after epoch {self.epoch}; '
                          'resume with --resume auto')
                break

    def _loader(self) -> torch.utils.data.DataLoader:
        rank, world = self.context['rank'], self.context['world']
        indices = list(range(rank, len(self.dataset), world))
        return torch.utils.data.DataLoader(
            torch.utils.data.Subset(self.dataset, indices), batch_size=self.settings.batch_size,
            num_workers=self.settings.workers, collate_fn=collate, drop_last=True,
            persistent_workers=False)

    def _train_epoch(self, epoch: int) -> None:
        self._apply_schedule(epoch)
        self.dataset.set_epoch(epoch)
        self.network.train()
        if self.settings.freeze_backbone_norm:
            for module in self._backbone_norms():
                module.eval()
        loader = self._loader()
        progress = tqdm(loader, desc=f'epoch {epoch}/{self.settings.epochs}', disable=not self.is_main,
                        unit='batch', dynamic_ncols=True)
        tick, pairs = time.monotonic(), 0
        for step, batch in enumerate(progress, start=1):
            terms = self._step(batch)
            pairs += self.settings.batch_size * self.context['world']
            if step % self.settings.log_every == 0 or step == len(loader):
                elapsed = time.monotonic() - tick
                row = {'epoch': epoch, 'step': step, 'pairs': pairs,
                       **{k: float(v) for k, v in terms.items()},
                       'lr': self.optimizer.param_groups[0]['lr'], 'pairs_per_s': pairs / max(elapsed, 1e-9),
                       'elapsed_s': elapsed}
                self.history.append(row)
                progress.set_postfix(loss=f'{row["loss"]:.3f}', pps=f'{row["pairs_per_s"]:.1f}')

    def _step(self, batch: Dict[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
        batch = {k: v.to(self.device) for k, v in batch.items()}
        cls_logits, box_ltrb = self.network(batch['template'], batch['search'])
        terms = siamtpn_loss(cls_logits, box_ltrb, batch, self.settings.loss_weights)
        self.optimizer.zero_grad(set_to_none=True)
        terms['loss'].backward()
        trainable = [p for p in self.model.parameters() if p.requires_grad]
        nn.utils.clip_grad_norm_(trainable, self.settings.grad_clip)
        self.optimizer.step()
        if self.ema is not None:
            self.ema.update_parameters(self.model)
        return {k: v.detach() for k, v in terms.items()}

    def _sync_buffers(self) -> None:
        """Make every rank's BatchNorm statistics rank 0's, so all ranks hold the same model."""
        if self.context['world'] > 1:
            for buffer in self.model.buffers():
                dist.broadcast(buffer, src=0)

    def save(self, path: str) -> None:
        """Write a resumable checkpoint in the official layout ('net', 'epoch', ...) plus our config."""
        os.makedirs(os.path.dirname(path), exist_ok=True)
        temporary = path + '.partial'
        torch.save({'epoch': self.epoch, 'net_type': 'SiamTPN', 'net': self.model.state_dict(),
                    'optimizer': self.optimizer.state_dict(), 'lr_scheduler': self.scheduler.state_dict(),
                    'siamtpn_config': asdict(self.model_config), 'history': self.history,
                    'train_settings': {k: v for k, v in asdict(self.settings).items()
                                       if k != 'loss_weights'},
                    'loss_weights': asdict(self.settings.loss_weights),
                    'pair_settings': asdict(self.pair_settings),
                    **({'net_ema': self.ema.module.state_dict(), 'ema_updates': int(self.ema.n_averaged)}
                       if self.ema is not None else {})},
                   temporary)
        os.replace(temporary, path)

    def _load_initial_weights(self, path: str) -> None:
        """Load every weight of a tracker checkpoint (raises CheckpointError if it is another network)."""
        state, _ = load_state_dict(path)
        check_state_dict(self.model, state, path)
        self.model.load_state_dict(state)
        if self.is_main:
            print(f'initial weights: {path} ({len(state)} tensors)')

    def resume(self, path: str) -> None:
        """Continue from a checkpoint written by `save`: weights, optimiser, schedule, epoch and log."""
        state = torch.load(path, map_location=self.device, weights_only=True)
        self.model.load_state_dict(state['net'])
        if self.ema is not None and 'net_ema' in state:
            self.ema.module.load_state_dict(state['net_ema'])
            self.ema.n_averaged.fill_(int(state.get('ema_updates', 1)))
        self.optimizer.load_state_dict(state['optimizer'])
        self.scheduler.load_state_dict(state['lr_scheduler'])
        # The schedule given now wins (a run may be shortened or lengthened when it is resumed); the
        # learning rates follow from it and the epochs done.
        self.scheduler.step_size = self.settings.lr_drop_epoch
        self.epoch = int(state['epoch'])
        drops = self.epoch // self.settings.lr_drop_epoch
        for group, base in zip(self.optimizer.param_groups, self.scheduler.base_lrs):
            group['lr'] = base * self.scheduler.gamma ** drops
        self.history = list(state.get('history', []))

    def _write_logs(self) -> None:
        out = self.settings.output_dir
        with open(os.path.join(out, 'train_log.csv'), 'w', newline='') as handle:
            writer = csv.DictWriter(handle, fieldnames=LOG_FIELDS)
            writer.writeheader()
            writer.writerows({k: row.get(k, '') for k in LOG_FIELDS} for row in self.history)
        epochs = sorted({int(r['epoch']) for r in self.history})
        summary = {'epochs_done': self.epoch, 'model': asdict(self.model_config),
                   'per_epoch_loss': {e: sum(r['loss'] for r in self.history if r['epoch'] == e)
                                      / max(1, sum(1 for r in self.history if r['epoch'] == e))
                                      for e in epochs}}
        with open(os.path.join(out, 'train_summary.json'), 'w') as handle:
            json.dump(summary, handle, indent=2)
        plot_losses(self.history, os.path.join(out, 'loss.png'))


def export_model(checkpoint: str, path: str, calibration: Optional[PairDataset] = None,
                 averaged: bool = False, average_with: Sequence[str] = ()) -> None:
    """Write a training checkpoint's weights as a deployable siamtpn_ros checkpoint.

    With `calibration`, the head's BatchNorm statistics are first re-estimated on those pairs
    (see `batchnorm.recalibrate_batchnorm`); the export records how many. `averaged` takes the
    moving average of the weights (the checkpoint must hold one); `average_with` instead averages the
    checkpoint's weights with those of earlier checkpoints (SWA over epochs).
    """
    state = torch.load(checkpoint, map_location='cpu', weights_only=True)
    if averaged and 'net_ema' not in state:
        raise ValueError(f'{checkpoint}: no averaged weights (train with --ema-decay)')
    weights, extra = state['net_ema' if averaged else 'net'], {'averaged_weights': averaged}
    if average_with:
        weights = average_state_dicts([*average_with, checkpoint])
        extra['averaged_checkpoints'] = [os.path.basename(p) for p in [*average_with, checkpoint]]
    if calibration is not None:
        model = SiamTPN(SiamTPNConfig.from_record(state['siamtpn_config']))
        model.load_state_dict(weights)
        extra['batchnorm_pairs'] = recalibrate_batchnorm(model, calibration)
        weights = model.state_dict()
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    save_checkpoint(path, weights, state['siamtpn_config'], epoch=state['epoch'], **extra)


def plot_losses(history: Sequence[Dict[str, float]], path: str) -> None:
    """Loss terms against training pairs seen."""
    if not history:
        return
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    seen, total = [], 0
    last_epoch_pairs: Dict[int, int] = {}
    for row in history:
        base = sum(v for e, v in last_epoch_pairs.items() if e < row['epoch'])
        last_epoch_pairs[int(row['epoch'])] = int(row['pairs'])
        total = base + int(row['pairs'])
        seen.append(total)
    figure, axis = plt.subplots(figsize=(8, 4.5))
    for key in ('loss', 'cls', 'giou', 'l1'):
        axis.plot(seen, [r[key] for r in history], label=key)
    axis.set_xlabel('training pairs')
    axis.set_ylabel('loss')
    axis.set_yscale('log')
    axis.grid(True, alpha=0.3)
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
