"""Inference backends: `torch` (fp32 reference); further backends plug in behind the same interface."""
from typing import Callable, Dict

from ..errors import SiamTPNError
from ..models.siamtpn import SiamTPN
from .base import InferenceBackend
from .torch_backend import TorchBackend

_FACTORIES: Dict[str, Callable[..., InferenceBackend]] = {
    'torch': lambda model, precision: TorchBackend(model),
}


def available_backends() -> list:
    """Names accepted by `create_backend`."""
    return sorted(_FACTORIES)


def create_backend(name: str, model: SiamTPN, precision: str = 'fp32') -> InferenceBackend:
    """Build the named backend around a loaded model."""
    if name not in _FACTORIES:
        raise SiamTPNError(f"unknown backend '{name}' (available: {', '.join(available_backends())})")
    if name == 'torch' and precision != 'fp32':
        raise SiamTPNError(f"backend 'torch' runs fp32 only, not '{precision}'")
    return _FACTORIES[name](model, precision)


__all__ = ['InferenceBackend', 'TorchBackend', 'available_backends', 'create_backend']
