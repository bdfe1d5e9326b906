"""Plain configuration of the SiamTPN network."""
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Tuple


@dataclass(frozen=True)
class SiamTPNConfig:
    """Sizes of every part of the network; the defaults are the official shufflenet_l345_192."""

    stage_channels: Tuple[int, int, int, int] = (24, 116, 232, 464)
    stage_repeats: Tuple[int, int, int] = (4, 8, 4)
    width: int = 192
    heads: int = 6
    mlp_ratio: int = 4
    neck_blocks: int = 2
    self_pool: int = 2
    p3_pool: int = 4
    head_channels: int = 96
    template_size: int = 80
    search_size: int = 320
    # The context the network was trained to see: crop side / sqrt(box area), template and search.
    template_factor: float = 1.5
    search_factor: float = 5.0
    stride: int = 16
    unused_blocks: Tuple[str, ...] = field(default=('block_l4_2', 'block_l4_3'))

    @classmethod
    def from_record(cls, recorded: Mapping[str, Any]) -> 'SiamTPNConfig':
        """Rebuild a configuration saved with a checkpoint (lists back to tuples); empty: the defaults."""
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in recorded.items()})

    def feature_size(self, input_size: int) -> int:
        """Side of the P4 map (stride 16) for an input crop of `input_size` pixels."""
        return self.pyramid_sizes(input_size)[1]

    def pyramid_sizes(self, input_size: int) -> Tuple[int, int, int]:
        """Sides of the P3, P4, P5 maps (strides 8, 16, 32) for an input crop of `input_size` pixels."""
        sizes, size = [], input_size
        # conv1 (stride 2, pad 1, k3), maxpool (same), then the first unit of each stage: stride-2 steps.
        for step in range(5):
            size = (size - 1) // 2 + 1
            if step >= 2:
                sizes.append(size)
        return sizes[0], sizes[1], sizes[2]


PRESETS: Dict[str, SiamTPNConfig] = {
    'official': SiamTPNConfig(),
    # ShuffleNetV2 0.5x, one narrow fusion block, 256 px search: trainable from scratch on two CPU cores.
    'demo': SiamTPNConfig(stage_channels=(24, 48, 96, 192), width=96, heads=4, neck_blocks=1,
                          head_channels=64, search_size=256, unused_blocks=()),
}
