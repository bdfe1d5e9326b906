"""A TReFPN described to one of the fused-neck C kernels (`neck_amx.c`, `neck_avx2.c`), one call per frame.

Both kernels take the same structures (`Neck`, `Block`, `Linear`, `Norm`) and the same entry points
(`neck_forward`, `neck_workspace_floats`); they differ in how the weights are packed, the CPU features
they need and whether they run a worker pool. A subclass names those; `FusedNeck(model.fpn,
model.config.pyramid_sizes(search_size), threads)` then `neck(p3, t4, t5)` on the lateral convs' outputs
as token matrices (fp32, row-major) returns the fused P4 tokens.
"""
import ctypes
import os
from typing import List, Optional

import numpy as np
import torch
from torch import nn

from ..errors import KernelUnavailableError, SiamTPNError
from ..models.neck import AttentionBlock, TReFPN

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


def declare_entry_points(library: ctypes.CDLL, pooled: bool) -> ctypes.CDLL:
    """Set the argument and result types of a fused-neck library's functions."""
    library.neck_forward.argtypes = [ctypes.POINTER(_Neck)] + [ctypes.c_void_p] * 4
    library.neck_workspace_floats.restype = ctypes.c_size_t
    library.neck_workspace_floats.argtypes = [ctypes.c_int] * 6
    if pooled:
        library.neck_pool_create.restype = ctypes.c_void_p
        library.neck_pool_create.argtypes = [ctypes.c_int]
        library.neck_pool_destroy.argtypes = [ctypes.c_void_p]
    return library


class FusedNeck:
    """A TReFPN's weights packed for a fused-neck kernel, one search size, one caller at a time.

    Subclasses set `kernel_name` (for messages), `pooled` (whether the kernel has a worker pool) and
    implement `load_kernel`, `pack_weight` and `check_sizes`.
    """

    kernel_name = 'fused'
    pooled = False

    def __init__(self, fpn: TReFPN, feature_sides: List[int], threads: int = 1) -> None:
        first = fpn.rpn[0].block_l4_1
        dim, heads, hidden = first.norm1.normalized_shape[0], first.attn.heads, first.mlp.fc1.out_features
        self.check_sizes(dim, heads, hidden)
        self._lib = self.load_kernel()
        self.sides = tuple(feature_sides)
        self._keep: list = []  # every array a C pointer refers to
        blocks = [self._block(block, source) for fusion in fpn.rpn
                  for block, source in ((fusion.block_l4_1, SOURCE_SELF), (fusion.block_l5_l4, SOURCE_P5),
                                        (fusion.block_l3_l4, SOURCE_P3))]
        self._blocks = (_Block * len(blocks))(*blocks)
        # Pool workers besides the caller's thread spin during a forward pass, so never more threads
        # than cores this process may use; a kernel without a pool runs on the caller's thread.
        self.threads = max(1, min(threads, len(os.sched_getaffinity(0)))) if self.pooled else 1
        work = np.zeros(self._lib.neck_workspace_floats(dim, hidden, *self.sides, self.threads) + 16,
                        dtype=np.float32)
        offset = (-work.ctypes.data % 64) // 4  # 64-byte aligned start
        self._work = work[offset:]
        self._pool = self._lib.neck_pool_create(self.threads) if self.pooled else None
        self._neck = _Neck(dim, heads, hidden, *self.sides, len(fpn.rpn), self._blocks,
                           self._work.ctypes.data, self._pool)
        self.dim = dim

    def load_kernel(self) -> ctypes.CDLL:
        """Build (once) and load the kernel; KernelUnavailableError where it cannot run here."""
        raise NotImplementedError

    def pack_weight(self, weight: torch.Tensor) -> np.ndarray:
        """Pack an (out, in) weight in the kernel's layout."""
        raise NotImplementedError

    def check_sizes(self, dim: int, heads: int, hidden: int) -> None:
        """Raise KernelUnavailableError for a width or head count the kernel does not handle."""

    def __del__(self) -> None:
        pool, self._pool = getattr(self, '_pool', None), None
        if pool:
            self._lib.neck_pool_destroy(pool)

    def _array(self, values: np.ndarray) -> int:
        self._keep.append(values)
        return values.ctypes.data

    def _linear(self, layer: nn.Module) -> _Linear:
        bias = layer.bias.detach().float().numpy().copy()
        return _Linear(self._array(self.pack_weight(layer.weight)), self._array(bias), layer.weight.shape[1],
                       bias.size)

    def _norm(self, norm: nn.LayerNorm) -> _Norm:
        return _Norm(self._array(norm.weight.detach().float().numpy().copy()),
                     self._array(norm.bias.detach().float().numpy().copy()), norm.eps)

    def _block(self, block: AttentionBlock, source: int) -> _Block:
        """Describe one block; the parts it does not have stay NULL (the kernel never reads them)."""
        attn = block.attn
        pooled = attn.pool > 1
        if source == SOURCE_P5 and pooled:
            raise KernelUnavailableError(f'the {self.kernel_name} neck does not pool P5')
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
                raise SiamTPNError(f'the {self.kernel_name} neck was built for {side}x{side} maps, '
                                   f'got {tokens.shape[0]} tokens')
            arrays.append(tokens)
        shape = (self.sides[1] ** 2, self.dim)
        if out is None:
            out = np.empty(shape, dtype=np.float32)
        elif out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous:
            raise SiamTPNError(f'the {self.kernel_name} neck writes a C-contiguous float32 {shape} array')
        self._lib.neck_forward(ctypes.byref(self._neck), *(a.ctypes.data for a in arrays), out.ctypes.data)
        return out
