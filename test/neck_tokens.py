"""The fused-neck kernels' inputs and reference output: the lateral convs' tokens and the torch neck's."""
from typing import List, Tuple

import numpy as np
import torch

from siamtpn_core.models.siamtpn import SiamTPN


def lateral_tokens(model: SiamTPN, image: torch.Tensor) -> Tuple[List[np.ndarray], List[int], np.ndarray]:
    """Return the lateral convs' outputs as token matrices, their sides, and the reference neck's tokens."""
    with torch.no_grad():
        features = list(model.backbone(image))
        fused = model.fpn(features)
        maps = [conv(f) for conv, f in zip(model.fpn.bottleneck, features)]
    tokens = [m[0].flatten(1).T.contiguous().numpy() for m in maps]
    return tokens, [m.shape[-1] for m in maps], fused[0].flatten(1).T.numpy()
