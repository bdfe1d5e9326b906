"""The fp32 PyTorch reference backend: the official network, traced once per crop size.

Tracing records the same operations eager mode runs, so the outputs are bit-identical (tested); what
it removes is the Python between them. That matters twice: ~15 % less time per frame, and the whole
forward pass runs without taking the GIL back between operations. In eager mode, one busy Python
thread beside the network (a ROS executor taking frames, say) stretched a 80 ms step to 460 ms here.
"""
import warnings
from typing import Optional, Tuple

import numpy as np
import torch
from torch import nn

from ..models.siamtpn import SiamTPN
from .base import check_crop, IMAGENET_MEAN, IMAGENET_STD, InferenceBackend


def normalize(crop: np.ndarray) -> torch.Tensor:
    """uint8 HWC RGB to the normalised NCHW float tensor, with the official arithmetic order."""
    x = torch.from_numpy(np.ascontiguousarray(crop)).float().permute(2, 0, 1).unsqueeze(0)
    mean = torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return ((x / 255.0) - mean) / std


def _plain_execution():
    """Run TorchScript without its optimising executor.

    That executor profiles the first two calls (~0.5 s each here, so the first tracked frames would be
    late) and then runs no faster; the plain interpreter runs the recorded operations as they are.
    """
    return torch.jit.optimized_execution(False)


class _SearchStep(nn.Module):
    def __init__(self, model: SiamTPN) -> None:
        super().__init__()
        self.model = model

    def forward(self, search: torch.Tensor, template: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        return self.model.track(search, template)


class _TemplateStep(nn.Module):
    def __init__(self, model: SiamTPN) -> None:
        super().__init__()
        self.model = model

    def forward(self, template: torch.Tensor) -> torch.Tensor:
        return self.model.features(template)


class TorchBackend(InferenceBackend):
    """PyTorch on the CPU, fp32, graphs traced for fixed template and search sizes."""

    name = 'torch'
    precision = 'fp32'

    def __init__(self, model: SiamTPN, template_size: int = 80, search_size: int = 320) -> None:
        self.model = model.eval()
        self.sizes = (template_size, search_size)
        template = torch.zeros(1, 3, template_size, template_size)
        search = torch.zeros(1, 3, search_size, search_size)
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter('ignore', torch.jit.TracerWarning)  # shapes are fixed by design
            # Deprecated in favour of torch.compile/torch.export, which give neither bit-identical
            # outputs nor a forward pass free of the GIL; still supported by the pinned torch.
            warnings.simplefilter('ignore', DeprecationWarning)
            self._template_step = torch.jit.trace(_TemplateStep(self.model), (template,), check_trace=False)
            with _plain_execution():  # also the first runs, which set up the interpreter
                feature = self._template_step(template)
                self._search_step = torch.jit.trace(_SearchStep(self.model), (search, feature),
                                                    check_trace=False)
                self._search_step(search, feature)
        self.template_feature: Optional[torch.Tensor] = None

    @torch.inference_mode()
    def set_template(self, crop: np.ndarray) -> None:
        with _plain_execution():
            crop = normalize(check_crop(crop, self.sizes[0], 'template'))
            self.template_feature = self._template_step(crop)

    @torch.inference_mode()
    def search(self, crop: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        with _plain_execution():
            crop = normalize(check_crop(crop, self.sizes[1], 'search'))
            cls, box = self._search_step(crop, self.template_feature)
        return cls[0].numpy(), box[0].numpy()
