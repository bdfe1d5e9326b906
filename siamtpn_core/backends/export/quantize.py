"""int8 search graphs, calibrated on procedural frames rendered at build time (`calibration`), cached.

ONNX Runtime gets static QDQ quantization (`onnxruntime.quantization`), OpenVINO NNCF's post-training
quantization; both quantize the convolutions only (backbone, correlation and head), with per-channel
weights and min/max activation ranges. The transformer neck stays float: its products are small
(256-400 tokens of 96-256 channels), and in int8 they ran slower, not faster: OpenVINO without VNNI
(oneDNN capped at AVX2) spent 6x the fp32 time in its int8 FullyConnected nodes, and ONNX Runtime's QDQ
MatMuls made its whole search step 1.7x slower on the AMX machine; LayerNorm, softmax and GELU between
them would each need a dequantization too.

Only the search graph is quantized: it runs every frame, while the template graph runs once per target
and its fp32 feature keeps the correlation's kernel exact. The calibration feeds each search crop with
its own track's template feature, computed by the runtime's fp32 template graph.

Entries are cached under `$SIAMTPN_CACHE`, keyed by the model's digest, the crop sizes, the library's
version (onnxruntime; openvino and nncf), the calibration source's digest and the settings below (for
ONNX Runtime also whether this CPU saturates, which takes 7-bit weights): a node
start with a cache hit loads the int8 graph as fast as the fp32 one; a miss quantizes (seconds).
"""
import importlib.metadata
import logging
import pathlib
from typing import Callable, Dict, List, Tuple

import numpy as np

from ...cache import cache_root
from ...errors import SiamTPNError
from ...kernels.build import cpu_flags
from .cache import cached_files
from .calibration import CALIBRATION_DIGEST, calibration_crops
from .to_onnx import ExportedGraphs

QUANT_FORMAT = 2  # 2: ONNX Runtime's graph pre-processed
QUANTIZED_OPS = ('Conv',)  # ONNX operator types
# x86 int8 instructions without VNNI (VPMADDUBSW) add pairs of u8 x s8 products into int16, which
# saturates with 8-bit weights: there ONNX Runtime's graph takes 7-bit weights (`reduce_range`).
VNNI_FLAGS = ('avx512_vnni', 'avx_vnni', 'amx_int8')
Inputs = List[Dict[str, np.ndarray]]


def calibration_inputs(exported: ExportedGraphs, features: Callable[[List[np.ndarray]], List[np.ndarray]]
                       ) -> Inputs:
    """Return the search graph's inputs for each calibration search crop.

    `features` maps template crops to their fp32 template features.
    """
    crops = calibration_crops(exported.template_size, exported.search_size)
    templates = features(crops.templates)
    return [{'crop': crop[None], 'template': templates[track]}
            for crop, track in zip(crops.searches, crops.search_tracks)]


def _onnxruntime_features(template_path: str) -> Callable[[List[np.ndarray]], List[np.ndarray]]:
    import onnxruntime as ort
    session = ort.InferenceSession(template_path, providers=['CPUExecutionProvider'])
    return lambda crops: [session.run(None, {'crop': crop[None]})[0] for crop in crops]


def saturating_int8() -> bool:
    """Whether this CPU's int8 products saturate: x86 without VNNI (ARM and others: no)."""
    flags = cpu_flags()
    return 'avx2' in flags and not any(flag in flags for flag in VNNI_FLAGS)


def _quantize_onnxruntime(exported: ExportedGraphs, folder: pathlib.Path, reduce_range: bool) -> None:
    from onnxruntime.quantization import (CalibrationDataReader, CalibrationMethod, QuantFormat, QuantType,
                                          quantize_static)
    from onnxruntime.quantization.shape_inference import quant_pre_process

    class Reader(CalibrationDataReader):
        def __init__(self, inputs: Inputs) -> None:
            self._inputs = iter(inputs)

        def get_next(self):
            return next(self._inputs, None)

    inputs = calibration_inputs(exported, _onnxruntime_features(exported.paths['template']))
    # ONNX Runtime's own graph optimisations first (fused, folded): its QDQ graph then ran ~10 % faster.
    prepared = folder / 'prepared.onnx'
    quant_pre_process(exported.paths['search'], str(prepared))
    quantize_static(str(prepared), str(folder / 'search.onnx'), Reader(inputs),
                    quant_format=QuantFormat.QDQ, op_types_to_quantize=list(QUANTIZED_OPS), per_channel=True,
                    activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                    reduce_range=reduce_range, calibrate_method=CalibrationMethod.MinMax)
    prepared.unlink()


def _openvino_features(template_path: str) -> Callable[[List[np.ndarray]], List[np.ndarray]]:
    import openvino as ov
    compiled = ov.Core().compile_model(template_path, 'CPU', {'INFERENCE_PRECISION_HINT': 'f32'})
    return lambda crops: [compiled(crop[None])[0].copy() for crop in crops]


def _quantize_openvino(exported: ExportedGraphs, folder: pathlib.Path) -> None:
    try:
        import nncf
    except ImportError:
        raise _missing('openvino', 'nncf') from None
    import openvino as ov
    inputs = calibration_inputs(exported, _openvino_features(exported.paths['template']))
    model = ov.Core().read_model(exported.paths['search'])
    log = logging.getLogger('nncf')
    log.disabled = True  # it lists, at INFO, every node it leaves float, whatever level it is set to
    try:
        # MatMul is OpenVINO's name for the neck's products (ONNX MatMul); convolutions keep their defaults.
        quantized = nncf.quantize(model, nncf.Dataset(inputs), subset_size=len(inputs),
                                  preset=nncf.QuantizationPreset.PERFORMANCE,
                                  ignored_scope=nncf.IgnoredScope(types=['MatMul']))
    finally:
        log.disabled = False
    ov.save_model(quantized, str(folder / 'search.xml'), compress_to_fp16=False)


def _missing(runtime: str, package: str) -> SiamTPNError:
    wanted = 'onnxruntime' if runtime == 'onnxruntime' else 'openvino nncf'
    return SiamTPNError(f"int8 with backend '{runtime}' needs the {package} package: pip install {wanted}")


def _library_versions(runtime: str) -> Dict[str, str]:
    """Versions the entry depends on; read from the package metadata, so a cache hit never imports nncf."""
    packages = ('onnxruntime',) if runtime == 'onnxruntime' else ('openvino', 'nncf')
    versions = {}
    for package in packages:
        try:
            versions[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            raise _missing(runtime, package) from None
    return versions


# runtime -> (files of the entry, quantizer)
_RUNTIMES = {'onnxruntime': (('search.onnx',), _quantize_onnxruntime),
             'openvino': (('search.xml', 'search.bin'), _quantize_openvino)}


def int8_search_graph(exported: ExportedGraphs, runtime: str) -> Tuple[str, bool]:
    """Path of the int8 search graph for `runtime` ('onnxruntime' or 'openvino'), quantizing on a miss.

    Returns (path, whether this call quantized it).
    """
    names, quantizer = _RUNTIMES[runtime]
    # OpenVINO's plugin deals with saturation itself (NNCF's overflow fix); ONNX Runtime runs what it gets.
    settings = {'reduce_range': saturating_int8()} if runtime == 'onnxruntime' else {}
    key = {'format': QUANT_FORMAT, 'model': exported.model_digest, 'template_size': exported.template_size,
           'search_size': exported.search_size, 'runtime': runtime, 'libraries': _library_versions(runtime),
           'calibration': CALIBRATION_DIGEST, 'quantized_ops': list(QUANTIZED_OPS), 'settings': settings}
    folder = cache_root() / (f'{exported.model_digest[:16]}-t{exported.template_size}-s{exported.search_size}'
                             f'-int8-{runtime}')
    files, built = cached_files(folder, key, names, lambda staging: quantizer(exported, staging, **settings))
    return files[names[0]], built
