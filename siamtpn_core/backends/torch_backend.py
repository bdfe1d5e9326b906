"""The fp32 PyTorch reference backend (the official network, eager mode)."""
from typing import Optional, Tuple

import numpy as np
import torch

from ..models.siamtpn import SiamTPN
from .base import IMAGENET_MEAN, IMAGENET_STD, InferenceBackend


def normalize(crop: np.ndarray) -> torch.Tensor:
    """uint8 HWC RGB to the normalised NCHW float tensor, with the official arithmetic order."""
    x = torch.from_numpy(np.ascontiguousarray(crop)).float().permute(2, 0, 1).unsqueeze(0)
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return ((x / 255.0) - mean) / std


class TorchBackend(InferenceBackend):
    """Eager PyTorch on the CPU."""

    name = 'torch'
    precision = 'fp32'

    def __init__(self, model: SiamTPN) -> None:
        self.model = model.eval()
        self.template_feature: Optional[torch.Tensor] = None

    @torch.inference_mode()
    def set_template(self, crop: np.ndarray) -> None:
        self.template_feature = self.model.features(normalize(crop))

    @torch.inference_mode()
    def search(self, crop: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        cls, box = self.model.track(normalize(crop), self.template_feature)
        return cls[0].numpy(), box[0].numpy()
