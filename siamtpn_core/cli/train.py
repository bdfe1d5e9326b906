"""Train SiamTPN: `train --data procedural:1 --data got10k:/data/got10k/train:1 --output runs/x`.

Distributed: `torchrun --nproc_per_node N -m siamtpn_core.cli.train ...` (gloo on CPU, nccl on GPUs).
"""
import argparse
import os
import sys
from dataclasses import replace
from typing import List, Optional, Sequence, Tuple

from ..errors import CheckpointError
from ..models.config import PRESETS
from ..training.losses import LossWeights
from ..training.pairs import PairProcessor, PairSettings
from ..training.sampling import PairDataset
from ..training.datasets import DatasetEntryError, PairSource, open_source
from ..training.teacher import TeacherError
from ..training.trainer import (CHECKPOINT_PATTERN, export_model, latest_checkpoint, Trainer,
                                TrainSettings)


def parse_data(specs: Sequence[str], seed: int, negative_probability: float = 0.0
               ) -> Tuple[List[PairSource], List[float]]:
    """`kind:root:ratio` (or `procedural:ratio`) specifications to sources and mixing ratios."""
    sources, ratios = [], []
    for spec in specs:
        parts = spec.split(':')
        kind = parts[0]
        if kind == 'procedural':
            root, ratio = '', parts[1] if len(parts) > 1 else '1'
        elif len(parts) >= 2:
            root = ':'.join(parts[1:-1]) if len(parts) > 2 else parts[1]
            ratio = parts[-1] if len(parts) > 2 else '1'
        else:
            raise ValueError(f'--data {spec!r}: expected kind:root[:ratio] or procedural[:ratio]')
        sources.append(open_source(kind, root, seed=seed, negative_probability=negative_probability))
        ratios.append(float(ratio))
    return sources, ratios


def calibration_pairs(sources: Sequence[PairSource], ratios: Sequence[float], trainer: Trainer, count: int,
                      seed: int) -> Optional[PairDataset]:
    """`count` pairs of the real (non-procedural) sources, cropped as in training but unblurred."""
    if count <= 0:
        return None
    real = [(s, r) for s, r in zip(sources, ratios) if s.name != 'procedural'] or list(zip(sources, ratios))
    training = trainer.dataset.processor
    processor = PairProcessor(replace(training.settings, blur_probability=0.0), training.grid)
    return PairDataset([s for s, _ in real], [r for _, r in real], processor, count, seed + 1)


def build_parser() -> argparse.ArgumentParser:
    """Command-line options; defaults follow the official recipe."""
    defaults = TrainSettings(output_dir='')
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--data', action='append', default=[], metavar='KIND:ROOT:RATIO',
                   help='a training source: got10k, lasot, trackingnet, coco, stills (with a root) or '
                        'procedural; '
                        'repeat to mix (default: procedural:1)')
    p.add_argument('--output', required=True, help='run folder: checkpoints, train_log.csv, loss.png')
    p.add_argument('--model', choices=sorted(PRESETS), default='official', help='network configuration')
    p.add_argument('--search-size', type=int, help="override the configuration's search crop size")
    p.add_argument('--search-factor', type=float,
                   help="override the search crop's context (side / sqrt(box area); the preset's: 5.0)")
    p.add_argument('--template-size', type=int, help='override the template crop size')
    p.add_argument('--width', type=int, help='override the neck width C (a multiple of --heads)')
    p.add_argument('--heads', type=int, help='override the attention heads')
    p.add_argument('--neck-blocks', type=int, help='override the number of fusion blocks')
    p.add_argument('--head-channels', type=int, help='override the correlation head width')
    p.add_argument('--stage-channels', type=int, nargs=4, metavar=('STEM', 'C2', 'C3', 'C4'),
                   help='override the ShuffleNetV2 widths (0.5x: 24 48 96 192; 1.0x: 24 116 232 464)')
    for name in ('epochs', 'lr_drop_epoch', 'pairs_per_epoch', 'batch_size', 'seed', 'workers', 'threads',
                 'log_every', 'backbone_frozen_epochs', 'backbone_trained_stages'):
        p.add_argument('--' + name.replace('_', '-'), type=int, default=getattr(defaults, name))
    for name in ('lr', 'backbone_lr_scale', 'weight_decay', 'grad_clip', 'max_minutes', 'ema_decay'):
        p.add_argument('--' + name.replace('_', '-'), type=float, default=getattr(defaults, name))
    p.add_argument('--train-stem', action='store_true', help='train conv1 (frozen in the recipe)')
    p.add_argument('--train-backbone-norm', action='store_true',
                   help='train the backbone BatchNorms (frozen in the recipe; helps from scratch)')
    p.add_argument('--blur-probability', type=float, default=0.0,
                   help='chance per crop of a Gaussian, motion or low-resolution blur')
    p.add_argument('--backbone-weights', default='',
                   help='pretrained ShuffleNetV2 weights: a NanoDet checkpoint or a torchvision state_dict')
    p.add_argument('--init-weights', default='',
                   help='fine-tune: start from this tracker checkpoint (same network; fresh optimiser and '
                        'schedule; --resume continues a run instead)')
    p.add_argument('--negative-probability', type=float, default=0.0,
                   help='chance that a stills pair is a negative: the search crop shows another object of '
                        'the same class, scored as background (the distractor-aware recipe)')
    p.add_argument('--teacher', default='',
                   help='distil from NanoTrack v2: the folder of its two ONNX files (for instance '
                        '../shared/peers/nanotrack_v2); the classifier also learns its score maps')
    p.add_argument('--distill-weight', type=float, default=5.0,
                   help="weight of the teacher's term (with --teacher; the class term's is 5)")
    p.add_argument('--export-averaged', action='store_true',
                   help='export the moving average of the weights (needs --ema-decay)')
    p.add_argument('--export-swa', type=int, default=1, metavar='K',
                   help='export the mean of the last K epochs\' weights (SWA over epochs; 1: the last)')
    p.add_argument('--resume', default='', help="a checkpoint to continue from, or 'auto' for the latest")
    p.add_argument('--export', default='', help='after training, write the final weights here (deployable)')
    p.add_argument('--bn-pairs', type=int, default=0,
                   help='before exporting, re-estimate the head BatchNorm statistics on this many pairs of '
                        'the non-procedural sources (0: keep the training averages)')
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Entry point of the `train` executable."""
    args = build_parser().parse_args(argv)
    names = ('search_size', 'search_factor', 'template_size', 'width', 'heads', 'neck_blocks',
             'head_channels')
    overrides = {name: getattr(args, name) for name in names if getattr(args, name)}
    if args.stage_channels:
        overrides['stage_channels'] = tuple(args.stage_channels)
    model = replace(PRESETS[args.model], **overrides)
    if model.width % model.heads:
        print(f'train: width {model.width} is not a multiple of heads {model.heads}', file=sys.stderr)
        return 2
    settings = TrainSettings(
        output_dir=args.output, epochs=args.epochs, lr_drop_epoch=args.lr_drop_epoch,
        pairs_per_epoch=args.pairs_per_epoch, batch_size=args.batch_size, lr=args.lr,
        backbone_lr_scale=args.backbone_lr_scale, weight_decay=args.weight_decay, grad_clip=args.grad_clip,
        freeze_stem=not args.train_stem, freeze_backbone_norm=not args.train_backbone_norm, seed=args.seed,
        workers=args.workers, threads=args.threads, log_every=args.log_every, max_minutes=args.max_minutes,
        backbone_weights=args.backbone_weights, init_weights=args.init_weights,
        backbone_frozen_epochs=args.backbone_frozen_epochs,
        backbone_trained_stages=args.backbone_trained_stages, ema_decay=args.ema_decay,
        teacher_dir=args.teacher,
        loss_weights=LossWeights(distill=args.distill_weight if args.teacher else 0.0))
    if not 0 <= args.backbone_trained_stages <= 3:
        print('train: --backbone-trained-stages must be 0 to 3', file=sys.stderr)
        return 2
    pair_settings = PairSettings.for_model(model, blur_probability=args.blur_probability)
    try:
        sources, ratios = parse_data(args.data or ['procedural:1'], args.seed, args.negative_probability)
    except (DatasetEntryError, ValueError) as exc:
        print(f'train: {exc}', file=sys.stderr)
        return 2
    os.makedirs(args.output, exist_ok=True)
    try:
        trainer = Trainer(model, settings, sources, ratios, pair_settings)
    except (CheckpointError, TeacherError) as exc:
        print(f'train: {exc}', file=sys.stderr)
        return 2
    resume = latest_checkpoint(args.output) if args.resume == 'auto' else args.resume
    if resume:
        trainer.resume(resume)
        if trainer.is_main:
            print(f'resumed from {resume} (epoch {trainer.epoch})')
    try:
        trainer.train()
    except KeyboardInterrupt:
        print('interrupted; the last finished epoch is saved, continue with --resume auto', file=sys.stderr)
        return 130
    if args.export and trainer.is_main:
        final = latest_checkpoint(args.output)
        calibration = calibration_pairs(sources, ratios, trainer, args.bn_pairs, args.seed)
        earlier = [os.path.join(args.output, 'checkpoints', CHECKPOINT_PATTERN.format(epoch=e))
                   for e in range(trainer.epoch - args.export_swa + 1, trainer.epoch)]
        export_model(final, args.export, calibration, averaged=args.export_averaged, average_with=earlier)
        print(f'exported {final} -> {args.export}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
