"""TReFPN: the pooling-attention transformer that fuses P3 and P5 into P4."""
import math
from typing import List, Optional, Tuple

import torch
from torch import nn


class PoolingAttention(nn.Module):
    """Multi-head attention whose keys/values may be average-pooled (`pool` > 1) before projection."""

    def __init__(self, dim: int, heads: int, pool: int) -> None:
        super().__init__()
        self.heads = heads
        self.scale = (dim // heads) ** -0.5
        self.pool = pool
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.proj = nn.Linear(dim, dim)
        if pool > 1:
            self.sr = nn.Conv2d(dim, dim, kernel_size=1)
            self.norm = nn.LayerNorm(dim)
            self.act = nn.GELU()
            self.avg = nn.AvgPool2d(pool, pool)

    def _reduce(self, y: torch.Tensor) -> torch.Tensor:
        b, n, c = y.shape
        side = math.isqrt(int(n))  # int(): shapes are constants when traced for export
        fmap = y.transpose(1, 2).reshape(b, c, side, side)
        fmap = self.sr(self.avg(fmap))
        return self.act(self.norm(fmap.flatten(2).transpose(1, 2)))

    def forward(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return self.attend(x, self._reduce(y) if self.pool > 1 else y)

    def attend(self, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        """Attention of queries `x` over an already reduced key/value source `y`."""
        b, n, c = x.shape
        d = c // self.heads
        q = self.q(x).reshape(b, n, self.heads, d).transpose(1, 2)
        kv = self.kv(y).reshape(b, -1, 2, self.heads, d).permute(2, 0, 3, 1, 4)
        attn = (q @ kv[0].transpose(-2, -1)) * self.scale
        out = (attn.softmax(dim=-1) @ kv[1]).transpose(1, 2).reshape(b, n, c)
        return self.proj(out)


class Mlp(nn.Module):
    """Two linear layers with a GELU between them."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class AttentionBlock(nn.Module):
    """Pre-norm transformer block; with `cross` the keys/values come from a second token set."""

    def __init__(self, dim: int, heads: int, mlp_ratio: int, pool: int, cross: bool) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim)
        self.attn = PoolingAttention(dim, heads, pool)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = Mlp(dim, dim * mlp_ratio)
        if cross:
            self.norm3 = nn.LayerNorm(dim)

    def forward(self, x: torch.Tensor, y: Optional[torch.Tensor] = None) -> torch.Tensor:
        query = self.norm1(x)
        source = query if y is None else self.norm3(y)
        x = x + self.attn(query, source)
        return x + self.mlp(self.norm2(x))


class PyramidFusionBlock(nn.Module):
    """One TReFPN block: P4 attends to itself, to P5 and to P3; the sum is refined twice."""

    def __init__(self, dim: int, heads: int, mlp_ratio: int, self_pool: int, p3_pool: int,
                 unused_blocks: Tuple[str, ...] = ()) -> None:
        super().__init__()
        self.block_l4_1 = AttentionBlock(dim, heads, mlp_ratio, self_pool, cross=False)
        self.block_l5_l4 = AttentionBlock(dim, heads, mlp_ratio, 1, cross=True)
        self.block_l3_l4 = AttentionBlock(dim, heads, mlp_ratio, p3_pool, cross=True)
        # Official checkpoints carry these blocks; the official forward pass never runs them.
        for name in unused_blocks:
            setattr(self, name, AttentionBlock(dim, heads, mlp_ratio, self_pool, cross=False))

    def forward(self, p3: torch.Tensor, p4: torch.Tensor, p5: torch.Tensor) -> torch.Tensor:
        fused = self.block_l4_1(p4) + self.block_l5_l4(p4, p5) + self.block_l3_l4(p4, p3)
        return self.block_l4_1(self.block_l4_1(fused))


class TReFPN(nn.Module):
    """1x1 lateral convs to a common width, then the fusion blocks over P4 tokens."""

    def __init__(self, in_channels: Tuple[int, int, int], dim: int, heads: int, mlp_ratio: int,
                 blocks: int, self_pool: int, p3_pool: int, unused_blocks: Tuple[str, ...] = ()) -> None:
        super().__init__()
        self.bottleneck = nn.ModuleList(nn.Conv2d(c, dim, kernel_size=1) for c in in_channels)
        self.rpn = nn.ModuleList(
            PyramidFusionBlock(dim, heads, mlp_ratio, self_pool, p3_pool, unused_blocks)
            for _ in range(blocks))

    def forward(self, features: List[torch.Tensor]) -> torch.Tensor:
        p3, p4, p5 = (conv(f) for conv, f in zip(self.bottleneck, features))
        b, c, h, w = p4.shape
        t3, t4, t5 = (f.flatten(2).transpose(1, 2) for f in (p3, p4, p5))
        for block in self.rpn:
            t4 = block(t3, t4, t5)
        return t4.transpose(1, 2).reshape(b, c, h, w)
