"""The SiamTPN network: shared backbone and neck for both branches, correlation head."""
from typing import Dict, Tuple

import torch
from torch import nn

from .backbone import Backbone
from .config import SiamTPNConfig
from .head import CorrelationHead
from .neck import TReFPN


class SiamTPN(nn.Module):
    """Siamese Transformer Pyramid Network with the official module names."""

    def __init__(self, config: SiamTPNConfig = SiamTPNConfig()) -> None:
        super().__init__()
        self.config = config
        self.backbone = Backbone(config.stage_channels, config.stage_repeats)
        self.fpn = TReFPN(tuple(config.stage_channels[1:]), config.width, config.heads, config.mlp_ratio,
                          config.neck_blocks, config.self_pool, config.p3_pool, config.unused_blocks)
        self.head = CorrelationHead(config.width, config.head_channels)

    def features(self, image: torch.Tensor) -> torch.Tensor:
        """Backbone and neck: a normalised (N,3,H,W) crop to its fused P4 map."""
        return self.fpn(list(self.backbone(image)))

    def pyramid(self, image: torch.Tensor) -> Dict[str, torch.Tensor]:
        """Every intermediate of one branch, for inspection and equivalence tests."""
        p3, p4, p5 = self.backbone(image)
        return {'p3': p3, 'p4': p4, 'p5': p5, 'neck': self.fpn([p3, p4, p5])}

    def track(self, search: torch.Tensor, template_feature: torch.Tensor
              ) -> Tuple[torch.Tensor, torch.Tensor]:
        """Search step: class logits (N,HW,2) and ltrb distances (N,HW,4) for a search crop."""
        return self.head(self.features(search), template_feature)

    def forward(self, template: torch.Tensor, search: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        return self.track(search, self.features(template))

    def used_parameter_count(self) -> int:
        """Parameters the forward pass uses (the unused neck blocks excluded)."""
        unused = set(self.config.unused_blocks)
        return sum(p.numel() for name, p in self.named_parameters()
                   if not any(f'.{u}.' in name for u in unused))
