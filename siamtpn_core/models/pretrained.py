"""Pretrained ShuffleNetV2 weights for the backbone, from NanoDet (COCO) or torchvision (ImageNet) files.

Both layouts name the ShuffleNetV2 tensors as our `backbone.body` does (`conv1.*`, `stage2.*` ...):
NanoDet nests them under `state_dict['backbone.*']`, torchvision keeps them flat beside `conv5.*`/`fc.*`.
Files are read with `weights_only=True` onto the CPU, so GPU-saved weights load and no pickled code runs.
"""
import os
from dataclasses import dataclass
from typing import Any, Dict, Mapping, Tuple

import torch
from torch import nn

from ..checkpoint import mismatch_error
from ..errors import CheckpointError

# Counters BatchNorm keeps for its momentum; they carry no weights, and some exporters drop them.
_COUNTER_SUFFIX = 'num_batches_tracked'
# (prefix, layout): ours and the official SiamTPN, then NanoDet; torchvision has none
_PREFIXES = (('backbone.body.', 'siamtpn'), ('backbone.', 'nanodet'))


@dataclass(frozen=True)
class BackboneLoadReport:
    """What `load_backbone_weights` took from a file and what it left out."""

    path: str
    layout: str
    loaded: int
    ignored: Tuple[str, ...]

    def summary(self) -> str:
        """One line for logs: the tensors taken and the kinds of tensors left out."""
        groups = sorted({key.split('.')[0] for key in self.ignored})
        left = f'; left out {len(self.ignored)} ({", ".join(groups)})' if self.ignored else ''
        return f'backbone weights: {self.loaded} tensors from {self.path} ({self.layout} layout){left}'


def _read_tensors(path: str) -> Dict[str, torch.Tensor]:
    if not os.path.isfile(path):
        raise CheckpointError(f'{path}: backbone weights file not found')
    try:
        obj: Any = torch.load(path, map_location='cpu', weights_only=True)
    except Exception as exc:  # torch raises many types for damaged or unsafe files
        raise CheckpointError(f'{path}: unreadable backbone weights ({type(exc).__name__}: {exc})') from None
    for wrapper in ('state_dict', 'net', 'model'):
        if isinstance(obj, Mapping) and isinstance(obj.get(wrapper), Mapping):
            obj = obj[wrapper]
    if not isinstance(obj, Mapping):
        raise CheckpointError(f'{path}: no state_dict found in the backbone weights file')
    tensors = {k[len('module.'):] if k.startswith('module.') else k: v
               for k, v in obj.items() if isinstance(v, torch.Tensor)}
    if not tensors:
        raise CheckpointError(f'{path}: the backbone weights file holds no tensors')
    return tensors


def _layout(tensors: Mapping[str, torch.Tensor]) -> Tuple[str, str]:
    """Name the layout of a file's tensors and the prefix its ShuffleNetV2 names carry."""
    for prefix, layout in _PREFIXES:
        if any(key.startswith(prefix) for key in tensors):
            return layout, prefix
    return 'torchvision', ''


def load_backbone_weights(body: nn.Module, path: str) -> BackboneLoadReport:
    """Load every tensor of `body` (a ShuffleNetV2Pyramid) from `path`; CheckpointError if any is absent.

    Names or shapes that do not fit (a backbone of another width, another network) are listed in the
    error; nothing is loaded then. Tensors of the file the backbone has no place for are reported.
    """
    path = os.fspath(path)
    tensors = _read_tensors(path)
    layout, prefix = _layout(tensors)
    view = {k[len(prefix):]: v for k, v in tensors.items() if k.startswith(prefix)}
    expected = {k: v for k, v in body.state_dict().items() if not k.endswith(_COUNTER_SUFFIX)}
    missing = sorted(k for k in expected if k not in view)
    misshaped = sorted(f'{k}: file {tuple(view[k].shape)} vs backbone {tuple(v.shape)}'
                       for k, v in expected.items() if k in view and view[k].shape != v.shape)
    if missing or misshaped:
        raise mismatch_error(f'{path} ({layout} layout) does not fit this ShuffleNetV2 backbone '
                             f'(stage widths {_stage_widths(body)}):',
                             {'missing': missing, 'mis-shaped': misshaped}, 'tensors', 6)
    counters = {k: view[k] for k in body.state_dict() if k.endswith(_COUNTER_SUFFIX) and k in view}
    taken = {**{k: view[k].to(v.dtype) for k, v in expected.items()}, **counters}
    body.load_state_dict(taken, strict=False)
    used = set(taken)
    # Counters of BatchNorms that are frozen here have no place to go and need none.
    ignored = tuple(sorted(k for k in tensors if not k.endswith(_COUNTER_SUFFIX)
                           and (not k.startswith(prefix) or k[len(prefix):] not in used)))
    return BackboneLoadReport(path, layout, len(taken), ignored)


def _stage_widths(body: nn.Module) -> Tuple[int, ...]:
    widths = [body.conv1[0].out_channels]
    for name in ('stage2', 'stage3', 'stage4'):
        stage = getattr(body, name, None)
        if stage is not None:
            widths.append(stage[0].branch2[-3].out_channels * 2)
    return tuple(widths)
