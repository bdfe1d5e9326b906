"""What `backend: auto` and `precision: auto` choose, per kind of CPU, from measured speeds.

Each kind's order lists (backend, precision) fastest first; 'auto' builds the first that runs here, and
an explicit backend with `precision: auto` takes that backend's first entry. int8 is listed only where
it was measured faster than the backend's other precisions on that kind of CPU *and* its OPE AUC on the
real sequences stayed within 0.02 of fp32 (README, *Speed per CPU kind*). Kinds nobody measured keep
the float order.
"""
import platform
from dataclasses import dataclass
from typing import Tuple

from ..kernels.build import cpu_flags

Choice = Tuple[str, str]


@dataclass(frozen=True)
class CpuKind:
    """A kind of CPU, the auto order measured on it and why."""

    name: str
    order: Tuple[Choice, ...]
    reason: str


FLOAT_ORDER: Tuple[Choice, ...] = (('amx', 'bf16'), ('openvino', 'bf16'), ('openvino', 'fp32'),
                                   ('torch', 'fp32'))
# No AVX2-only x86 CPU has bf16 (it comes with AVX-512 or AMX), so that kind lists fp32 alone.
# 'avx2' (the fused fp32 neck) is in no order: with oneDNN capped at AVX2 on the Xeon it ran level with
# openvino fp32 (official size, 320 px, one core: 65.2 against 65.4 ms of CPU a step), and on the Xeon's
# own AVX-512 slower (61.8 against 43.7); docs/speed_avx2_profile.md. It stays a backend to ask for.
AVX2_ORDER: Tuple[Choice, ...] = (('openvino', 'fp32'), ('onnxruntime', 'fp32'), ('torch', 'fp32'))

# The default model at its 256 px, one core, `Tracker.track()` per frame (scripts/benchmark_backends.py).
# x86-amx: 2026-12-17, an Intel Xeon with AMX; x86-avx512: that Xeon with oneDNN capped
# (ONEDNN_MAX_CPU_ISA), which reaches OpenVINO's and torch's kernels; x86-avx512-vnni: 2026-12-23, an
# Intel Xeon without bf16 or AMX, uncapped; x86-avx2: 2026-12-21, an AMD EPYC
# (AVX2, no AVX-512, no VNNI). int8 was nowhere faster, so no kind lists it; `precision: int8` still
# runs it where asked.
KINDS = {
    'x86-amx': CpuKind('x86-amx', FLOAT_ORDER,
                       'measured: amx bf16 219 FPS, openvino bf16 208, openvino fp32 131, openvino int8 87, '
                       'onnxruntime fp32 120, int8 86: int8 slower than fp32, bf16 faster still'),
    'x86-avx512': CpuKind('x86-avx512', FLOAT_ORDER,
                          'measured with oneDNN capped at AVX512_CORE_VNNI: openvino fp32 135 FPS, int8 94; '
                          'bf16 runs where the CPU has it, else fp32'),
    # OpenVINO runs bf16 on AVX-512 without avx512_bf16 by emulating it, and reports bf16: one core,
    # 2026-12-23, the default model: openvino bf16 8.7 FPS against fp32 128 (so the float order is wrong).
    'x86-avx512-vnni': CpuKind('x86-avx512-vnni', AVX2_ORDER,
                               'measured on an Intel Xeon (AVX-512 with VNNI, no avx512_bf16, no AMX): '
                               'openvino fp32 128 FPS, bf16 8.7 (emulated without avx512_bf16), torch 44.8'),
    'x86-avx2': CpuKind('x86-avx2', AVX2_ORDER,
                        'measured on an AMD EPYC (AVX2, no VNNI): openvino fp32 119 FPS, int8 108, '
                        'onnxruntime fp32 110, int8 81, torch 49.5: int8 slower than fp32, no bf16'),
    'other': CpuKind('other', FLOAT_ORDER, 'not measured: the float order (int8 is chosen only where it was '
                                           'measured faster with the accuracy kept)'),
}


def cpu_kind() -> CpuKind:
    """Return this machine's kind: by the x86 feature flags Linux reports, else 'other' (ARM among them)."""
    flags = cpu_flags()
    if platform.machine().lower() not in ('x86_64', 'amd64') or 'avx2' not in flags:
        return KINDS['other']
    if {'amx_tile', 'amx_bf16', 'amx_int8'} <= flags:
        return KINDS['x86-amx']
    if {'avx512f', 'avx512_vnni', 'avx512_bf16'} <= flags:
        return KINDS['x86-avx512']
    if {'avx512f', 'avx512_vnni'} <= flags:
        return KINDS['x86-avx512-vnni']
    return KINDS['x86-avx2']


def fastest_precision(backend: str, kind: CpuKind) -> str:
    """`precision: auto` for an explicit backend: its first entry in the kind's order, else fp32."""
    return next((precision for name, precision in kind.order if name == backend),
                'bf16' if backend in ('openvino', 'amx') else 'fp32')
