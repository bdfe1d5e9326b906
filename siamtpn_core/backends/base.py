"""The interface every inference backend offers the tracker."""
from abc import ABC, abstractmethod
from typing import Tuple

import numpy as np

from ..errors import SiamTPNError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def check_crop(crop: np.ndarray, size: int, what: str) -> np.ndarray:
    """Return `crop` if it is the (size, size, 3) crop a backend built for `size` takes; else raise."""
    if crop.shape != (size, size, 3):
        raise SiamTPNError(f'{what} crop has shape {tuple(crop.shape)}, the backend was built for '
                           f'{size}x{size} RGB')
    return crop


class InferenceBackend(ABC):
    """Runs the network on uint8 RGB crops; normalisation is the backend's business."""

    name: str = 'abstract'
    precision: str = 'fp32'

    @abstractmethod
    def set_template(self, crop: np.ndarray) -> None:
        """Compute and keep the template feature of an (S,S,3) uint8 RGB crop."""

    @abstractmethod
    def search(self, crop: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Class logits (HW,2) and ltrb distances (HW,4) for an (S,S,3) uint8 RGB search crop."""
