"""The TReFPN neck run by `neck_amx.c`: weights packed for AMX once, one C call per frame.

Use `AmxNeck(model.fpn, model.config.pyramid_sizes(search_size), threads)` then `neck(p3, t4, t5)` on
the lateral convs' outputs as token matrices (fp32, row-major); it returns the fused P4 tokens. bf16
products with fp32 accumulation, as OpenVINO's bf16 mode computes them; any thread count gives the same
bits (the work is split by output columns, heads and rows, never along a sum).
"""
import ctypes
import os
import pathlib
from typing import List, Optional

import numpy as np
import torch
from torch import nn

from ..errors import KernelUnavailableError, SiamTPNError
from ..models.neck import AttentionBlock, TReFPN
from .build import cpu_flags, load_library

SOURCE = pathlib.Path(__file__).with_name('neck_amx.c')
REQUIRED_FLAGS = ('avx512f', 'avx512bw', 'avx512vl', 'avx512_bf16', 'amx_tile', 'amx_bf16')
SOURCE_SELF, SOURCE_P5, SOURCE_P3 = 0, 1, 2


class _Linear(ctypes.Structure):
    _fields_ = [('weight', ctypes.c_void_p), ('bias', ctypes.c_void_p), ('in_features', ctypes.c_int),
                ('out_features', ctypes.c_int)]


class _Norm(ctypes.Structure):
    _fields_ = [('gamma', ctypes.c_void_p), ('beta', ctypes.c_void_p), ('eps', ctypes.c_float)]


class _Block(ctypes.Structure):
    _fields_ = [(name, _Norm) for name in ('norm1', 'norm2', 'norm3', 'reduce_norm')] + \
               [(name, _Linear) for name in ('q', 'kv', 'proj', 'fc1', 'fc2', 'reduce')] + \
               [('source', ctypes.c_int), ('pool', ctypes.c_int)]


class _Neck(ctypes.Structure):
    _fields_ = [(name, ctypes.c_int)
                for name in ('dim', 'heads', 'hidden', 'side3', 'side4', 'side5', 'fusion_blocks')] + \
               [('blocks', ctypes.POINTER(_Block)), ('work', ctypes.c_void_p), ('pool', ctypes.c_void_p)]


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
    library = load_library(SOURCE)
    library.neck_forward.argtypes = [ctypes.POINTER(_Neck)] + [ctypes.c_void_p] * 4
    library.neck_workspace_floats.restype = ctypes.c_size_t
    library.neck_workspace_floats.argtypes = [ctypes.c_int] * 6
    library.neck_pool_create.restype = ctypes.c_void_p
    library.neck_pool_create.argtypes = [ctypes.c_int]
    library.neck_pool_destroy.argtypes = [ctypes.c_void_p]
    if library.neck_request_amx() != 0:
        raise KernelUnavailableError('Linux refused this process the AMX tile state (arch_prctl)')
    return library


class AmxNeck:
    """A TReFPN's weights packed for `neck_amx.c`, one search size, one caller at a time."""

    def __init__(self, fpn: TReFPN, feature_sides: List[int], threads: int = 1) -> None:
        first = fpn.rpn[0].block_l4_1
        dim, heads, hidden = first.norm1.normalized_shape[0], first.attn.heads, first.mlp.fc1.out_features
        if dim % heads or dim // heads > 32:
            raise KernelUnavailableError(f'the AMX neck needs head widths of at most 32, not {dim}/{heads}')
        self._lib = load_kernel()
        self.sides = tuple(feature_sides)
        self._keep: list = []  # every array a C pointer refers to
        blocks = [self._block(block, source) for fusion in fpn.rpn
                  for block, source in ((fusion.block_l4_1, SOURCE_SELF), (fusion.block_l5_l4, SOURCE_P5),
                                        (fusion.block_l3_l4, SOURCE_P3))]
        self._blocks = (_Block * len(blocks))(*blocks)
        # Workers besides the caller's thread; they sleep between forward passes, but spin during one,
        # so never more threads than cores this process may use.
        self.threads = max(1, min(threads, len(os.sched_getaffinity(0))))
        work = np.zeros(self._lib.neck_workspace_floats(dim, hidden, *self.sides, self.threads) + 16,
                        dtype=np.float32)
        offset = (-work.ctypes.data % 64) // 4  # 64-byte aligned start
        self._work = work[offset:]
        self._pool = self._lib.neck_pool_create(self.threads)
        self._neck = _Neck(dim, heads, hidden, *self.sides, len(fpn.rpn), self._blocks,
                           self._work.ctypes.data, self._pool)
        self.dim = dim

    def __del__(self) -> None:
        pool, self._pool = getattr(self, '_pool', None), None
        if pool:
            self._lib.neck_pool_destroy(pool)

    def _array(self, values: np.ndarray) -> int:
        self._keep.append(values)
        return values.ctypes.data

    def _linear(self, layer: nn.Module) -> _Linear:
        bias = layer.bias.detach().float().numpy().copy()
        packed = pack_weight(layer.weight)
        return _Linear(self._array(packed), self._array(bias), packed.shape[1] * 2, bias.size)

    def _norm(self, norm: nn.LayerNorm) -> _Norm:
        return _Norm(self._array(norm.weight.detach().float().numpy().copy()),
                     self._array(norm.bias.detach().float().numpy().copy()), norm.eps)

    def _block(self, block: AttentionBlock, source: int) -> _Block:
        """Describe one block; the parts it does not have stay NULL (the kernel never reads them)."""
        attn = block.attn
        pooled = attn.pool > 1
        if source == SOURCE_P5 and pooled:
            raise KernelUnavailableError('the AMX neck does not pool P5')
        return _Block(norm1=self._norm(block.norm1), norm2=self._norm(block.norm2),
                      norm3=self._norm(block.norm3) if source != SOURCE_SELF else _Norm(),
                      reduce_norm=self._norm(attn.norm) if pooled else _Norm(),
                      q=self._linear(attn.q), kv=self._linear(attn.kv), proj=self._linear(attn.proj),
                      fc1=self._linear(block.mlp.fc1), fc2=self._linear(block.mlp.fc2),
                      reduce=self._linear(attn.sr) if pooled else _Linear(), source=source, pool=attn.pool)

    def __call__(self, p3: np.ndarray, t4: np.ndarray, t5: np.ndarray,
                 out: Optional[np.ndarray] = None) -> np.ndarray:
        """Fused P4 tokens (side4^2, dim) from the lateral P3, P4, P5 tokens (fp32, row-major).

        `out`, when given, is a C-contiguous float32 array of that shape to write them into.
        """
        arrays = []
        for tokens, side in zip((p3, t4, t5), self.sides):
            tokens = np.ascontiguousarray(tokens, dtype=np.float32).reshape(-1, self.dim)
            if tokens.shape[0] != side * side:
                raise SiamTPNError(f'the AMX neck was built for {side}x{side} maps, '
                                   f'got {tokens.shape[0]} tokens')
            arrays.append(tokens)
        shape = (self.sides[1] ** 2, self.dim)
        if out is None:
            out = np.empty(shape, dtype=np.float32)
        elif out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous:
            raise SiamTPNError(f'the AMX neck writes a C-contiguous float32 {shape} array')
        self._lib.neck_forward(ctypes.byref(self._neck), *(a.ctypes.data for a in arrays), out.ctypes.data)
        return out
