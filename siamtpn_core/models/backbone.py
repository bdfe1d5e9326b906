"""ShuffleNetV2 feature pyramid (P3/P4/P5) as the official SiamTPN backbone builds it."""
from typing import List, Tuple

import torch
from torch import nn


class FrozenBatchNorm2d(nn.Module):
    """BatchNorm2d with fixed statistics and affine parameters (stored as buffers)."""

    def __init__(self, channels: int, eps: float = 1e-5) -> None:
        super().__init__()
        self.eps = eps
        self.register_buffer('weight', torch.ones(channels))
        self.register_buffer('bias', torch.zeros(channels))
        self.register_buffer('running_mean', torch.zeros(channels))
        self.register_buffer('running_var', torch.ones(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        scale = self.weight * (self.running_var + self.eps).rsqrt()
        shift = self.bias - self.running_mean * scale
        return x * scale.view(1, -1, 1, 1) + shift.view(1, -1, 1, 1)


def channel_shuffle(x: torch.Tensor, groups: int) -> torch.Tensor:
    """Interleave the channels of `groups` equal groups."""
    b, c, h, w = x.shape
    x = x.view(b, groups, c // groups, h, w).transpose(1, 2).contiguous()
    return x.view(b, c, h, w)


def _norm(channels: int, frozen: bool) -> nn.Module:
    return FrozenBatchNorm2d(channels) if frozen else nn.BatchNorm2d(channels)


class InvertedResidual(nn.Module):
    """ShuffleNetV2 unit; a stride-2 unit carries ordinary BatchNorm2d, as in the official code."""

    def __init__(self, inp: int, oup: int, stride: int) -> None:
        super().__init__()
        self.stride = stride
        half = oup // 2
        frozen = stride == 1
        if stride == 2:
            self.branch1 = nn.Sequential(
                nn.Conv2d(inp, inp, 3, 2, 1, groups=inp, bias=False), _norm(inp, frozen),
                nn.Conv2d(inp, half, 1, 1, 0, bias=False), _norm(half, frozen), nn.ReLU(inplace=True))
        branch_in = inp if stride == 2 else half
        self.branch2 = nn.Sequential(
            nn.Conv2d(branch_in, half, 1, 1, 0, bias=False), _norm(half, frozen), nn.ReLU(inplace=True),
            nn.Conv2d(half, half, 3, stride, 1, groups=half, bias=False), _norm(half, frozen),
            nn.Conv2d(half, half, 1, 1, 0, bias=False), _norm(half, frozen), nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.stride == 1:
            x1, x2 = x.chunk(2, dim=1)
            out = torch.cat((x1, self.branch2(x2)), dim=1)
        else:
            out = torch.cat((self.branch1(x), self.branch2(x)), dim=1)
        return channel_shuffle(out, 2)


class ShuffleNetV2Pyramid(nn.Module):
    """ShuffleNetV2 without its final 1x1 conv, returning the outputs of stages 2, 3 and 4."""

    def __init__(self, stage_channels: Tuple[int, ...], stage_repeats: Tuple[int, ...]) -> None:
        super().__init__()
        stem = stage_channels[0]
        self.conv1 = nn.Sequential(
            nn.Conv2d(3, stem, 3, 2, 1, bias=False), FrozenBatchNorm2d(stem), nn.ReLU(inplace=True))
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        inp = stem
        for index, (repeats, oup) in enumerate(zip(stage_repeats, stage_channels[1:]), start=2):
            units: List[nn.Module] = [InvertedResidual(inp, oup, 2)]
            units += [InvertedResidual(oup, oup, 1) for _ in range(repeats - 1)]
            setattr(self, f'stage{index}', nn.Sequential(*units))
            inp = oup

    def forward(self, x: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.maxpool(self.conv1(x))
        p3 = self.stage2(x)
        p4 = self.stage3(p3)
        p5 = self.stage4(p4)
        return p3, p4, p5


class Backbone(nn.Module):
    """Wrapper that gives the checkpoint's `backbone.body.*` key layout."""

    def __init__(self, stage_channels: Tuple[int, ...], stage_repeats: Tuple[int, ...]) -> None:
        super().__init__()
        self.body = ShuffleNetV2Pyramid(stage_channels, stage_repeats)

    def forward(self, x: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.body(x)
