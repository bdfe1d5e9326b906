"""The TReFPN neck run by `neck_avx2.c`: fp32 weights packed in 16-column panels once, one C call a frame.

Use `Avx2Neck(model.fpn, model.config.pyramid_sizes(search_size))` then `neck(p3, t4, t5)` as the AMX
neck (`fused_neck.FusedNeck`). fp32 throughout, so it matches torch to summation order; the kernel runs
on the caller's thread only.
"""
import ctypes
import pathlib
from typing import List

import numpy as np
import torch

from ..errors import KernelUnavailableError
from .build import cpu_flags, load_library
from .fused_neck import declare_entry_points, FusedNeck

SOURCE = pathlib.Path(__file__).with_name('neck_avx2.c')
REQUIRED_FLAGS = ('avx2', 'fma')
COMPILE_FLAGS = ('-O3', '-std=c11', '-fPIC', '-shared', '-mavx2', '-mfma')
PANEL = 16


def missing_flags() -> List[str]:
    """List the CPU features the kernel uses that this CPU lacks (all of them off x86)."""
    flags = cpu_flags()
    return [flag for flag in REQUIRED_FLAGS if flag not in flags]


def avx2_available() -> bool:
    """Whether this CPU has the AVX2 and FMA features the kernel uses."""
    return not missing_flags()


def build_library() -> ctypes.CDLL:
    """Load the compiled kernel (built into the cache once), without checking the CPU."""
    return load_library(SOURCE, COMPILE_FLAGS)


def load_kernel() -> ctypes.CDLL:
    """Build (once) and load the kernel; KernelUnavailableError where the CPU lacks AVX2 or FMA."""
    if not avx2_available():
        raise KernelUnavailableError(f'the AVX2 neck needs a CPU with {" and ".join(missing_flags())}')
    library = declare_entry_points(build_library(), pooled=False)
    if not library.neck_cpu_supported():  # cpuid, beside what Linux reports
        raise KernelUnavailableError('the AVX2 neck needs a CPU with avx2 and fma (cpuid reports neither)')
    return library


def pack_weight(weight: torch.Tensor) -> np.ndarray:
    """Pack an (out, in) weight as 16-column panels of W^T: [out/16][in][16] fp32."""
    matrix = weight.detach().float().reshape(weight.shape[0], -1).numpy()
    out_features, in_features = matrix.shape
    if out_features % PANEL or in_features % 8:
        raise KernelUnavailableError('the AVX2 neck needs layer outputs in multiples of 16 and inputs in '
                                     f'multiples of 8, not {in_features}x{out_features}')
    return np.ascontiguousarray(matrix.reshape(out_features // PANEL, PANEL, in_features).transpose(0, 2, 1))


class Avx2Neck(FusedNeck):
    """A TReFPN's weights packed for `neck_avx2.c`, one search size, one caller at a time."""

    kernel_name = 'AVX2'

    def load_kernel(self) -> ctypes.CDLL:
        """Load the AVX2 kernel, or raise KernelUnavailableError."""
        return load_kernel()

    def pack_weight(self, weight: torch.Tensor) -> np.ndarray:
        """16-column fp32 panels."""
        return pack_weight(weight)

    def check_sizes(self, dim: int, heads: int, hidden: int) -> None:
        """Heads a multiple of 8 wide (ymm columns)."""
        if dim % heads or (dim // heads) % 8:
            raise KernelUnavailableError(f'the AVX2 neck needs head widths in multiples of 8, '
                                         f'not {dim}/{heads}')
