"""Inference backends behind one interface: `torch`, `onnxruntime`, `openvino`, `amx` and `avx2`.

`torch` is the fp32 reference; `amx` and `avx2` run OpenVINO with a fused-neck kernel of ours.
"""
import warnings
from typing import Dict, Tuple

from ..errors import KernelUnavailableError, SiamTPNError
from ..models.siamtpn import SiamTPN
from .auto import cpu_kind, fastest_precision, FLOAT_ORDER
from .base import InferenceBackend
from .torch_backend import TorchBackend

# backend -> precisions it accepts; 'auto' precision is the backend's fastest on this kind of CPU
PRECISIONS: Dict[str, Tuple[str, ...]] = {'torch': ('fp32', 'auto'),
                                          'onnxruntime': ('fp32', 'int8', 'auto'),
                                          'openvino': ('fp32', 'bf16', 'int8', 'auto'),
                                          'amx': ('bf16', 'auto'),
                                          'avx2': ('fp32', 'auto'),
                                          'auto': ('fp32', 'bf16', 'int8', 'auto')}
INT8_BACKENDS = (('openvino', 'int8'), ('onnxruntime', 'int8'))
# Backends whose neck is a kernel of ours: asked for where it cannot run, they run 'openvino' and say why.
KERNEL_BACKENDS = ('amx', 'avx2')


def available_backends() -> list:
    """Names accepted by `create_backend` (optional ones may still lack their package)."""
    return sorted(PRECISIONS)


def create_backend(name: str, model: SiamTPN, precision: str = 'fp32', template_size: int = 80,
                   search_size: int = 320, threads: int = 1) -> InferenceBackend:
    """Build the named backend around a loaded model, for fixed crop sizes.

    'auto' builds the first entry of this CPU kind's order (`auto.cpu_kind()`) that runs here (with a
    precision other than auto, only entries of that precision); each runs only where it works (amx:
    AMX-BF16 and a C compiler; avx2: AVX2, FMA and a C compiler; openvino bf16: the package, and bf16
    where the CPU has it, else it runs f32 and says so). The backend's `name` and `precision` say which
    it took.
    """
    if name not in PRECISIONS:
        raise SiamTPNError(f"unknown backend '{name}' (available: {', '.join(available_backends())})")
    if precision not in PRECISIONS[name]:
        raise SiamTPNError(f"backend '{name}' runs {' or '.join(PRECISIONS[name])}, not '{precision}'")
    if name == 'auto':
        return _fastest_backend(model, precision, template_size, search_size, threads)
    if precision == 'auto':
        precision = fastest_precision(name, cpu_kind())
    try:
        return _build(name, model, precision, template_size, search_size, threads)
    except KernelUnavailableError as error:
        if name not in KERNEL_BACKENDS:
            raise
        warnings.warn(f"backend '{name}' cannot run here ({error}); running 'openvino' instead",
                      RuntimeWarning)
    return _build('openvino', model, precision, template_size, search_size, threads)


def _build(name: str, model: SiamTPN, precision: str, template_size: int, search_size: int,
           threads: int) -> InferenceBackend:
    """Exactly the named backend; KernelUnavailableError where its kernel (amx, avx2) cannot run."""
    if name == 'torch':
        return TorchBackend(model, template_size, search_size)
    if name == 'onnxruntime':
        from .onnxruntime_backend import OnnxRuntimeBackend
        return OnnxRuntimeBackend(model, template_size, search_size, threads, precision)
    if name == 'amx':
        from .amx_backend import AmxBackend
        return AmxBackend(model, template_size, search_size, threads)
    if name == 'avx2':
        from .avx2_backend import Avx2Backend
        return Avx2Backend(model, template_size, search_size, threads)
    from .openvino_backend import OpenVinoBackend
    return OpenVinoBackend(model, template_size, search_size, threads, precision)


def _candidates(precision: str) -> Tuple[Tuple[str, str], ...]:
    """Return what 'auto' tries for `precision`: the kind's order, or its entries of that precision.

    A precision that the kind's order does not list (int8 not measured faster there, bf16 on a kind
    without it) is still honoured, by the backends that run it (bf16 runs fp32 where the CPU lacks it).
    """
    order = cpu_kind().order
    if precision == 'auto':
        return order
    listed = tuple(choice for choice in order if choice[1] == precision)
    others = tuple(c for c in FLOAT_ORDER + INT8_BACKENDS if c[1] == precision and c not in listed)
    return listed + others


def _fastest_backend(model: SiamTPN, precision: str, template_size: int, search_size: int,
                     threads: int) -> InferenceBackend:
    reasons = []
    for name, candidate in _candidates(precision):
        try:
            return _build(name, model, candidate, template_size, search_size, threads)
        except (SiamTPNError, RuntimeError, OSError) as error:  # KernelUnavailableError is a SiamTPNError
            reasons.append(f'{name} {candidate}: {error}')
    raise SiamTPNError('no backend runs here: ' + '; '.join(reasons))


__all__ = ['InferenceBackend', 'TorchBackend', 'available_backends', 'create_backend']
