"""Inference backends behind one interface: `torch` (the fp32 reference), `onnxruntime`, `openvino`, `amx`."""
import warnings
from typing import Dict, Tuple

from ..errors import KernelUnavailableError, SiamTPNError
from ..models.siamtpn import SiamTPN
from .base import InferenceBackend
from .torch_backend import TorchBackend

# backend -> precisions it accepts
PRECISIONS: Dict[str, Tuple[str, ...]] = {'torch': ('fp32',), 'onnxruntime': ('fp32',),
                                          'openvino': ('fp32', 'bf16'), 'amx': ('bf16',)}


def available_backends() -> list:
    """Names accepted by `create_backend` (optional ones may still lack their package)."""
    return sorted(PRECISIONS)


def create_backend(name: str, model: SiamTPN, precision: str = 'fp32', template_size: int = 80,
                   search_size: int = 320, threads: int = 1) -> InferenceBackend:
    """Build the named backend around a loaded model, for fixed crop sizes."""
    if name not in PRECISIONS:
        raise SiamTPNError(f"unknown backend '{name}' (available: {', '.join(available_backends())})")
    if precision not in PRECISIONS[name]:
        raise SiamTPNError(f"backend '{name}' runs {' or '.join(PRECISIONS[name])}, not '{precision}'")
    if name == 'torch':
        return TorchBackend(model, template_size, search_size)
    if name == 'onnxruntime':
        from .onnxruntime_backend import OnnxRuntimeBackend
        return OnnxRuntimeBackend(model, template_size, search_size, threads)
    if name == 'amx':
        from .amx_backend import AmxBackend
        try:
            return AmxBackend(model, template_size, search_size, threads)
        except KernelUnavailableError as error:
            warnings.warn(f"backend 'amx' cannot run here ({error}); running 'openvino' instead",
                          RuntimeWarning)
    from .openvino_backend import OpenVinoBackend
    return OpenVinoBackend(model, template_size, search_size, threads, precision)


__all__ = ['InferenceBackend', 'TorchBackend', 'available_backends', 'create_backend']
