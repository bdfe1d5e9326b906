"""Loading SiamTPN checkpoints without executing code from their pickles.

Official training checkpoints pickle objects of the official training code (`lib.train.admin.*`).
Those are rebuilt as inert placeholders; every other global outside a small allowlist of tensor
rebuilding functions is refused, so a crafted pickle cannot run code.
"""
import collections
import os
import pathlib
import pickle
import zipfile
from typing import Any, Dict, Mapping, Sequence, Tuple

import torch

from .errors import CheckpointError

PROJECT_FORMAT = 'siamtpn_ros/1'
_DATA = pathlib.Path(__file__).resolve().parent / 'data'
# The models trained here and shipped with the package, by name; `default` (the accurate one) is loaded
# when no weights are given. data/<file>.json records each one's training run, data and validation.
SHIPPED_MODELS = {'default': _DATA / 'siamtpn_default.pt', 'fast': _DATA / 'siamtpn_fast.pt'}
DEFAULT_MODEL = SHIPPED_MODELS['default']
FAST_MODEL = SHIPPED_MODELS['fast']


def shipped_model(name: str) -> pathlib.Path:
    """Return the path of the shipped model `name` names: 'default' (the accurate one) or 'fast'."""
    if name not in SHIPPED_MODELS:
        raise CheckpointError(f"no shipped model {name!r}: the models are {', '.join(SHIPPED_MODELS)}")
    return SHIPPED_MODELS[name]


_ALLOWED_GLOBALS = {
    ('collections', 'OrderedDict'): collections.OrderedDict,
    ('torch._utils', '_rebuild_tensor_v2'): torch._utils._rebuild_tensor_v2,
    ('torch._utils', '_rebuild_parameter'): torch._utils._rebuild_parameter,
    ('torch', 'Size'): torch.Size,
    ('builtins', 'set'): set,
    ('builtins', 'frozenset'): frozenset,
    ('builtins', 'tuple'): tuple,
    ('builtins', 'list'): list,
    ('builtins', 'dict'): dict,
}
_ALLOWED_GLOBALS.update({('torch', name): getattr(torch, name) for name in (
    'float32', 'float16', 'bfloat16', 'float64', 'int64', 'int32', 'uint8', 'bool')})
# Modules of the official training code whose objects ride along in its checkpoints.
_PLACEHOLDER_PREFIXES = ('lib.train.', 'lib.config.', 'lib.utils.', 'easydict', 'argparse')


class Placeholder:
    """An inert stand-in for an object of the official training code."""

    qualified_name = 'unknown'

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args = args

    def __setstate__(self, state: Any) -> None:
        self.state = state


def _placeholder(module: str, name: str) -> type:
    return type(name, (Placeholder,), {'qualified_name': f'{module}.{name}'})


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED_GLOBALS:
            return _ALLOWED_GLOBALS[(module, name)]
        if module.startswith(_PLACEHOLDER_PREFIXES):
            return _placeholder(module, name)
        raise CheckpointError(
            f'refusing to load: the checkpoint pickle names {module}.{name}, which is neither a '
            'tensor nor an object of the official training code (it could run code on load)')


class _RestrictedPickleModule:
    """What `torch.load(pickle_module=...)` needs: our Unpickler plus pickle's names."""

    Unpickler = _RestrictedUnpickler
    load = staticmethod(pickle.load)
    __name__ = 'siamtpn_restricted_pickle'


def _torch_load(path: str) -> Any:
    if not zipfile.is_zipfile(path):
        raise CheckpointError(f'{path}: not a torch checkpoint (no zip archive; truncated or foreign file?)')
    try:
        return torch.load(path, map_location='cpu', weights_only=False,
                          pickle_module=_RestrictedPickleModule)
    except CheckpointError as exc:
        raise CheckpointError(f'{path}: {exc}') from None
    except Exception as exc:  # torch raises many types for damaged archives
        raise CheckpointError(f'{path}: unreadable checkpoint ({type(exc).__name__}: {exc})') from None


def _extract_state_dict(obj: Any, path: str) -> Tuple[Dict[str, torch.Tensor], Dict[str, Any]]:
    """Find the state_dict in an official, project or bare checkpoint."""
    if isinstance(obj, Mapping) and obj.get('format') == PROJECT_FORMAT:
        return dict(obj['state_dict']), dict(obj.get('config', {}))
    if isinstance(obj, Mapping) and isinstance(obj.get('net'), Mapping):
        # Our training checkpoints keep the official layout and add the model's configuration.
        config = obj.get('siamtpn_config')
        return dict(obj['net']), dict(config) if isinstance(config, Mapping) else {}
    if isinstance(obj, Mapping) and obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
        return dict(obj), {}
    raise CheckpointError(f'{path}: no SiamTPN state_dict found (expected an official checkpoint with '
                          "'net', a bare state_dict, or a siamtpn_ros checkpoint)")


def load_state_dict(path: str) -> Tuple[Dict[str, torch.Tensor], Dict[str, Any]]:
    """Read a checkpoint file; returns its state_dict and the model config it records (may be empty)."""
    path = os.fspath(path)
    if not path:
        raise CheckpointError('no checkpoint path given')
    if not os.path.isfile(path):
        raise CheckpointError(f'{path}: checkpoint file not found')
    state, config = _extract_state_dict(_torch_load(path), path)
    state = {k[len('module.'):] if k.startswith('module.') else k: v for k, v in state.items()}
    return state, config


def check_state_dict(model: torch.nn.Module, state: Mapping[str, torch.Tensor], path: str = '') -> None:
    """Raise a CheckpointError listing missing, unexpected and mis-shaped keys."""
    expected = model.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    misshaped = sorted(f'{k}: checkpoint {tuple(state[k].shape)} vs model {tuple(v.shape)}'
                       for k, v in expected.items() if k in state and tuple(state[k].shape) != tuple(v.shape))
    if missing or unexpected or misshaped:
        groups = {'missing': missing, 'unexpected': unexpected, 'mis-shaped': misshaped}
        raise mismatch_error(f'{path or "checkpoint"} does not fit the SiamTPN network:', groups, 'keys', 12)


def mismatch_error(headline: str, groups: Mapping[str, Sequence[str]], noun: str,
                   shown: int) -> CheckpointError:
    """Build a CheckpointError: the headline, then each non-empty group's count and first `shown` names."""
    lines = [headline]
    for title, keys in groups.items():
        if keys:
            more = f' ... (+{len(keys) - shown} more)' if len(keys) > shown else ''
            names = ', '.join(keys[:shown]) + more
            lines.append(f'  {len(keys)} {title} {noun}: {names}')
    return CheckpointError('\n'.join(lines))


def save_checkpoint(path: str, state_dict: Mapping[str, torch.Tensor], config: Mapping[str, Any],
                    **extra: Any) -> None:
    """Write the project's own checkpoint format (plain tensors and builtins only)."""
    torch.save({'format': PROJECT_FORMAT, 'state_dict': dict(state_dict), 'config': dict(config), **extra},
               path)


def save_random_checkpoint(path: str, seed: int = 0) -> None:
    """Write seeded random SiamTPN weights in the project format, for tests and the weightless demo.

    PyTorch's default init saturates the outputs (scores of exactly 1.0), so the two output convolutions
    are scaled down to put scores and boxes in a realistic, discriminating range.
    """
    from .models.siamtpn import SiamTPN
    torch.manual_seed(seed)
    model = SiamTPN()
    with torch.no_grad():
        for tower in (model.head.cls_head, model.head.box_head):
            tower[2].weight.mul_(1e-3)
    save_checkpoint(path, model.state_dict(), {})
