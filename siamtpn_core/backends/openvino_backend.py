"""OpenVINO on the CPU, fp32 or bf16 (on CPUs with bf16 support; fp32 elsewhere, reported as such)."""
from typing import Tuple

import numpy as np

from ..errors import SiamTPNError
from ..models.siamtpn import SiamTPN
from .base import check_crop, InferenceBackend
from .onnx_export import cache_root, exported_graphs

_HINTS = {'fp32': 'f32', 'bf16': 'bf16'}


def _import_openvino():
    try:
        import openvino
    except ImportError:
        raise SiamTPNError("backend 'openvino' needs the openvino package: pip install openvino") from None
    return openvino


def _precision_name(value) -> str:
    text = str(value).lower()
    return 'bf16' if 'bf16' in text or 'bfloat16' in text else 'fp32' if 'f32' in text or 'float32' in text \
        else text


class OpenVinoBackend(InferenceBackend):
    """Compiled template and search models; one stream, `threads` inference threads, latency hint."""

    name = 'openvino'

    def __init__(self, model: SiamTPN, template_size: int, search_size: int, threads: int = 1,
                 precision: str = 'fp32') -> None:
        if precision not in _HINTS:
            raise SiamTPNError(f"backend 'openvino' runs fp32 or bf16, not '{precision}'")
        ov = self._ov = _import_openvino()
        template_path, search_path, self.exported = exported_graphs(model, template_size, search_size)
        core = ov.Core()
        config = {'INFERENCE_NUM_THREADS': threads, 'NUM_STREAMS': 1, 'PERFORMANCE_HINT': 'LATENCY',
                  'INFERENCE_PRECISION_HINT': _HINTS[precision],
                  # One compiled-blob cache per precision: OpenVINO's cache key alone mixed them up.
                  'CACHE_DIR': str(cache_root() / 'openvino' / precision),
                  'ENABLE_HYPER_THREADING': False}
        self._template = core.compile_model(core.read_model(template_path), 'CPU', config)
        self._search = core.compile_model(core.read_model(search_path), 'CPU', config)
        # What the plugin really runs: bf16 falls back to f32 on CPUs without bf16 support.
        self.precision = _precision_name(self._search.get_property('INFERENCE_PRECISION_HINT'))
        self._template_request, self._template_input = self._request_with_input(self._template, template_size)
        self._search_request, self._search_input = self._request_with_input(self._search, search_size)
        self._feature = None

    def _request_with_input(self, compiled, size: int):
        """Create an infer request whose crop input is a buffer of ours, set once.

        Copying each crop into it costs ~10 us; handing OpenVINO a new array every frame cost ~0.2 ms.
        """
        buffer = np.zeros((1, size, size, 3), dtype=np.uint8)
        request = compiled.create_infer_request()
        request.set_input_tensor(0, self._ov.Tensor(buffer, shared_memory=True))
        return request, buffer

    def set_template(self, crop: np.ndarray) -> None:
        np.copyto(self._template_input[0], check_crop(crop, self._template_input.shape[1], 'template'))
        self._template_request.infer()
        # Set once as the search request's second input; its memory is shared, so it must stay alive.
        self._feature = self._template_request.get_output_tensor(0).data.copy()
        self._search_request.set_input_tensor(1, self._ov.Tensor(self._feature, shared_memory=True))

    def search(self, crop: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        request = self._search_request
        np.copyto(self._search_input[0], check_crop(crop, self._search_input.shape[1], 'search'))
        request.infer()
        return request.get_output_tensor(0).data[0].copy(), request.get_output_tensor(1).data[0].copy()
