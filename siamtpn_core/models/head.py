"""Depthwise cross-correlation and the classification / box-regression towers."""
from typing import Tuple

import torch
import torch.nn.functional as F
from torch import nn


def depthwise_xcorr(search: torch.Tensor, kernel: torch.Tensor) -> torch.Tensor:
    """Correlate each search channel with the matching template channel ('same' padding)."""
    b, c, h, w = search.shape
    k = kernel.shape[-1]
    out = F.conv2d(search.reshape(1, b * c, h, w), kernel.reshape(b * c, 1, k, k),
                   groups=b * c, padding=k // 2)
    return out.reshape(b, c, out.shape[-2], out.shape[-1])


def _tower(inp: int, mid: int, out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Sequential(nn.Conv2d(inp, mid, 3, padding=1), nn.BatchNorm2d(mid), nn.ReLU(inplace=True)),
        nn.Sequential(nn.Conv2d(mid, mid, 3, padding=1), nn.BatchNorm2d(mid), nn.ReLU(inplace=True)),
        nn.Conv2d(mid, out, 1))


class CorrelationHead(nn.Module):
    """Class logits (N, HW, 2) and box side distances l, t, r, b (N, HW, 4), HW row-major."""

    def __init__(self, dim: int, mid: int) -> None:
        super().__init__()
        self.cls_head = _tower(dim, mid, 2)
        self.box_head = _tower(dim, mid, 4)

    def forward(self, search: torch.Tensor, template: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        corr = depthwise_xcorr(search, template)
        cls = self.cls_head(corr).flatten(2).transpose(1, 2)
        box = F.relu(self.box_head(corr)).flatten(2).transpose(1, 2)
        return cls, box
