"""The TReFPN neck run by `neck_amx.c`: weights packed for AMX once, one C call per frame.

Use `AmxNeck(model.fpn, model.config.pyramid_sizes(search_size), threads)` then `neck(p3, t4, t5)` on
the lateral convs' outputs as token matrices (fp32, row-major); it returns the fused P4 tokens. bf16
products with fp32 accumulation, as OpenVINO's bf16 mode computes them; any thread count gives the same
bits (the work is split by output columns, heads and rows, never along a sum).
"""
import ctypes
import pathlib
from typing import List

import numpy as np
import torch

from ..errors import KernelUnavailableError
from .build import cpu_flags, load_library
from .fused_neck import declare_entry_points, FusedNeck

SOURCE = pathlib.Path(__file__).with_name('neck_amx.c')
REQUIRED_FLAGS = ('avx512f', 'avx512bw', 'avx512vl', 'avx512_bf16', 'amx_tile', 'amx_bf16')
COMPILE_FLAGS = ('-O2', '-std=c11', '-fPIC', '-shared', '-mavx512f', '-mavx512bw', '-mavx512vl',
                 '-mavx512bf16', '-mfma', '-mamx-tile', '-mamx-bf16')


def missing_flags() -> List[str]:
    """List the CPU features the kernel uses that this CPU lacks."""
    flags = cpu_flags()
    return [flag for flag in REQUIRED_FLAGS if flag not in flags]


def amx_available() -> bool:
    """Whether this CPU has the AMX-BF16 and AVX-512 features the kernel uses."""
    return not missing_flags()


def to_bf16_bits(values: np.ndarray) -> np.ndarray:
    """float32 -> bfloat16 bit patterns (uint16), rounded to nearest even."""
    bits = np.ascontiguousarray(values, dtype=np.float32).view(np.uint32)
    return ((bits + 0x7FFF + ((bits >> 16) & 1)) >> 16).astype(np.uint16)


def pack_weight(weight: torch.Tensor) -> np.ndarray:
    """Pack an (out, in) weight as AMX's VNNI blocks of W^T: [out/16][in/2][16][2] bf16."""
    matrix = weight.detach().float().reshape(weight.shape[0], -1).numpy()
    out_features, in_features = matrix.shape
    if out_features % 32 or in_features % 32:
        raise KernelUnavailableError('the AMX neck needs layer sizes in multiples of 32, '
                                     f'not {in_features}x{out_features}')
    blocks = matrix.reshape(out_features // 16, 16, in_features // 2, 2).transpose(0, 2, 1, 3)
    return to_bf16_bits(blocks)


def load_kernel() -> ctypes.CDLL:
    """Build (once) and load the kernel, with AMX granted to this process; KernelUnavailableError if not."""
    if not amx_available():
        raise KernelUnavailableError(f'the AMX neck needs a CPU with {", ".join(missing_flags())}')
    library = declare_entry_points(load_library(SOURCE, COMPILE_FLAGS), pooled=True)
    if library.neck_request_amx() != 0:
        raise KernelUnavailableError('Linux refused this process the AMX tile state (arch_prctl)')
    return library


class AmxNeck(FusedNeck):
    """A TReFPN's weights packed for `neck_amx.c`, one search size, one caller at a time."""

    kernel_name = 'AMX'
    pooled = True

    def load_kernel(self) -> ctypes.CDLL:
        """Load the AMX kernel, or raise KernelUnavailableError."""
        return load_kernel()

    def pack_weight(self, weight: torch.Tensor) -> np.ndarray:
        """VNNI blocks of bf16."""
        return pack_weight(weight)

    def check_sizes(self, dim: int, heads: int, hidden: int) -> None:
        """Heads at most one tile (32 bf16) wide."""
        if dim % heads or dim // heads > 32:
            raise KernelUnavailableError(f'the AMX neck needs head widths of at most 32, not {dim}/{heads}')
