"""ONNX Runtime on the CPU (fp32), from the cached ONNX export of the model."""
from typing import Tuple

import numpy as np

from ..errors import SiamTPNError
from ..models.siamtpn import SiamTPN
from .base import InferenceBackend
from .onnx_export import exported_graphs


def _import_onnxruntime():
    try:
        import onnxruntime
    except ImportError:
        raise SiamTPNError("backend 'onnxruntime' needs the onnxruntime package: "
                           'pip install onnxruntime') from None
    return onnxruntime


class OnnxRuntimeBackend(InferenceBackend):
    """Two ORT sessions (template, search), `threads` intra-op threads, everything else sequential."""

    name = 'onnxruntime'
    precision = 'fp32'

    def __init__(self, model: SiamTPN, template_size: int, search_size: int, threads: int = 1) -> None:
        ort = _import_onnxruntime()
        paths, self.exported = exported_graphs(model, template_size, search_size)
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        providers = ['CPUExecutionProvider']
        self._template = ort.InferenceSession(paths['template'], options, providers=providers)
        self._search = ort.InferenceSession(paths['search'], options, providers=providers)
        self._feature = None

    def set_template(self, crop: np.ndarray) -> None:
        self._feature = self._template.run(None, {'crop': np.ascontiguousarray(crop)[None]})[0]

    def search(self, crop: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        inputs = {'crop': np.ascontiguousarray(crop)[None], 'template': self._feature}
        cls, box = self._search.run(None, inputs)
        return cls[0], box[0]
