"""Fast backends (onnxruntime, openvino): official equivalence within their precision, cache, clear errors."""
import builtins
import json
import warnings

import cv2
import numpy as np
import pytest

from conftest import SEQUENCES, require
from siamtpn_core import load_model, SiamTPNError, Tracker
from siamtpn_core.backends import create_backend
from siamtpn_core.backends.export import exported_graphs
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.evaluation.metrics import iou
from siamtpn_core.kernels.amx_neck import amx_available
from siamtpn_core.kernels.avx2_neck import avx2_available
from siamtpn_core.synthetic import ProceduralSequence
from siamtpn_core.tracker import class_scores

FP32_BACKENDS = [('onnxruntime', 'fp32'), ('openvino', 'fp32'), ('avx2', 'fp32')]


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path_factory.getbasetemp() / 'siamtpn_cache'))


@pytest.fixture(scope='module')
def reference_model(reference_checkpoint):
    return load_model(str(reference_checkpoint))


def _needs(backend: str) -> None:
    pytest.importorskip({'onnxruntime': 'onnxruntime', 'openvino': 'openvino', 'avx2': 'openvino'}[backend])


@pytest.mark.parametrize('backend, precision', FP32_BACKENDS)
def test_fp32_backends_match_official_network_outputs(reference_dir, reference_model, backend, precision):
    _needs(backend)
    ref = np.load(reference_dir / 'network_io.npz')
    engine = create_backend(backend, reference_model, precision, 80, 320, threads=1)
    ran = 'openvino' if backend == 'avx2' and not avx2_available() else backend  # it says so in a warning
    assert (engine.name, engine.precision) == (ran, 'fp32')
    engine.set_template(ref['template_crop_rgb'])
    cls, box = engine.search(ref['search_crop_rgb'])
    np.testing.assert_allclose(cls, ref['cls_logits'], atol=1e-4)
    np.testing.assert_allclose(box, ref['box_ltrb'][0], atol=1e-4)


def _run_trace(reference_dir, reference_checkpoint, backend, precision):
    trace = json.loads((reference_dir / 'tracker_trace.json').read_text())
    heads = np.load(reference_dir / 'tracker_head_outputs.npz')
    frames = require(SEQUENCES / trace['sequence'] / 'img', f"sequence {trace['sequence']}")
    tracker = Tracker.from_checkpoint(str(reference_checkpoint), backend=backend, precision=precision)
    read = lambda name: cv2.cvtColor(cv2.imread(str(frames / name)), cv2.COLOR_BGR2RGB)  # noqa: E731
    tracker.init(read('000001.jpg'), trace['init_bbox_xywh'])
    score_error, state_error = 0.0, 0.0
    for index, frame in enumerate(trace['frames']):
        result = tracker.track(read(frame['frame']), prior_xywh=frame['state_before'])
        score = class_scores(tracker.head_outputs[0])
        expected = class_scores(heads['cls_logits'][index])
        score_error = max(score_error, float(np.abs(score - expected).max()))
        offset = np.abs(np.subtract(result.box_xywh, frame['state_after'])).max()
        state_error = max(state_error, float(offset))
    return tracker, score_error, state_error


@pytest.mark.parametrize('backend, precision', FP32_BACKENDS)
def test_fp32_backends_reproduce_the_official_trace(reference_dir, reference_checkpoint, backend, precision):
    _needs(backend)
    _, score_error, state_error = _run_trace(reference_dir, reference_checkpoint, backend, precision)
    assert score_error < 1e-4 and state_error < 0.01, (score_error, state_error)


@pytest.mark.parametrize('backend', ['openvino', 'amx'])
def test_bf16_score_map_error_on_the_official_trace(reference_dir, reference_checkpoint, backend):
    _needs('openvino')
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)  # 'amx' runs 'openvino' on CPUs without AMX
        tracker, score_error, _ = _run_trace(reference_dir, reference_checkpoint, backend, 'bf16')
    # bf16 where the CPU has it (then the score map stays close); fp32, reported as such, elsewhere.
    assert tracker.backend.precision in ('bf16', 'fp32')
    assert score_error < (0.05 if tracker.backend.precision == 'bf16' else 1e-4), score_error
    assert tracker.settings()['precision'] == tracker.backend.precision


@pytest.mark.parametrize('backend', ['openvino', 'amx'])
def test_bf16_backend_boxes_agree_with_the_fp32_reference(backend):
    """Teacher-forced frames of a generated sequence and the shipped model (random weights cannot tell)."""
    _needs('openvino')
    if backend == 'amx' and not amx_available():
        from siamtpn_core.kernels.amx_neck import missing_flags
        pytest.skip(f'CPU lacks {", ".join(missing_flags())}: the amx backend runs openvino')
    sequence = ProceduralSequence(5, length=41, size=(480, 640))
    frames = [sequence.frame(i) for i in range(41)]
    trackers = [Tracker.from_checkpoint(str(DEFAULT_MODEL), backend=name, precision=precision)
                for name, precision in (('torch', 'fp32'), (backend, 'bf16'))]
    assert trackers[1].backend.name == backend and trackers[1].settings()['backend'] == backend
    for tracker in trackers:
        tracker.init(frames[0].image, frames[0].box_xywh)
    boxes = [], []
    for previous, frame in zip(frames, frames[1:]):
        if not previous.visible:
            continue
        for tracker, out in zip(trackers, boxes):
            out.append(tracker.track(frame.image, prior_xywh=previous.box_xywh).box_xywh)
    agreement = iou(np.array(boxes[0]), np.array(boxes[1]))
    assert len(agreement) >= 30 and np.mean(agreement >= 0.95) >= 0.9, np.round(agreement, 3)


def test_missing_optional_package_names_the_pip_package(project_checkpoint, monkeypatch):
    real_import = builtins.__import__

    def without_onnxruntime(name, *args, **kwargs):
        if name == 'onnxruntime':
            raise ImportError('No module named onnxruntime')
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, '__import__', without_onnxruntime)
    with pytest.raises(SiamTPNError, match='pip install onnxruntime'):
        Tracker.from_checkpoint(str(project_checkpoint), backend='onnxruntime')


def test_unsupported_precisions_are_refused(project_checkpoint):
    with pytest.raises(SiamTPNError, match="'onnxruntime' runs fp32"):
        Tracker.from_checkpoint(str(project_checkpoint), backend='onnxruntime', precision='bf16')
    with pytest.raises(SiamTPNError, match="'torch' runs fp32"):
        Tracker.from_checkpoint(str(project_checkpoint), precision='int8')


def test_stale_or_corrupt_cache_is_rebuilt(project_checkpoint, tmp_path, monkeypatch):
    _needs('onnxruntime')
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path))
    model = load_model(str(project_checkpoint))
    exported = exported_graphs(model, 80, 256)
    assert exported.built
    assert exported_graphs(model, 80, 256).built is False       # a valid entry is reused
    with open(exported.paths['search'], 'r+b') as handle:               # corrupt the search graph
        handle.seek(200)
        handle.write(b'\0' * 64)
    assert exported_graphs(model, 80, 256).built is True        # detected and rebuilt
    meta = exported.folder / 'meta.json'
    meta.write_text(meta.read_text().replace('"opset": 17', '"opset": 11'))   # stale key
    assert exported_graphs(model, 80, 256).built is True
    engine = create_backend('onnxruntime', model, 'fp32', 80, 256)
    engine.set_template(np.zeros((80, 80, 3), np.uint8))
    cls, box = engine.search(np.zeros((256, 256, 3), np.uint8))
    assert cls.shape == (256, 2) and box.shape == (256, 4)


@pytest.mark.parametrize('backend, precision', [('openvino', 'fp32'), ('amx', 'bf16')])
def test_openvino_refuses_a_crop_of_another_size(project_checkpoint, backend, precision):
    _needs('openvino')
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        engine = create_backend(backend, load_model(str(project_checkpoint)), precision, 80, 256, threads=1)
    with pytest.raises(SiamTPNError, match='built for 80x80'):
        engine.set_template(np.zeros((96, 96, 3), np.uint8))
    with pytest.raises(SiamTPNError, match='built for 80x80'):
        engine.set_template(np.zeros((80, 80, 1), np.uint8))  # np.copyto would have broadcast it
    engine.set_template(np.zeros((80, 80, 3), np.uint8))
    with pytest.raises(SiamTPNError, match='built for 256x256'):
        engine.search(np.zeros((320, 320, 3), np.uint8))


def _expected_auto(precision: str) -> tuple:
    """What 'auto' must pick on this machine: the first of amx > openvino bf16 > openvino fp32 > torch."""
    try:
        import openvino  # noqa: F401
    except ImportError:
        return ('torch', 'fp32')
    if precision == 'fp32':
        return ('openvino', 'fp32')
    return ('amx', 'bf16') if amx_available() else ('openvino', None)  # None: bf16 where the CPU has it


@pytest.mark.parametrize('precision', ['auto', 'fp32', 'bf16'])
def test_auto_backend_takes_the_fastest_that_runs_here(reference_model, precision):
    backend = create_backend('auto', reference_model, precision, 80, 256)
    name, expected_precision = _expected_auto(precision)
    assert backend.name == name
    assert expected_precision is None or backend.precision == expected_precision


def test_auto_backend_without_amx_openvino_or_onnxruntime(reference_model, monkeypatch):
    import siamtpn_core.kernels.amx_neck as amx_neck
    monkeypatch.setattr(amx_neck, 'amx_available', lambda: False)
    real_import = builtins.__import__

    def no_runtimes(name, *args, **kwargs):
        if name.split('.')[0] in ('openvino', 'onnxruntime'):
            raise ImportError(f'no {name} here')
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, '__import__', no_runtimes)
    backend = create_backend('auto', reference_model, 'auto', 80, 256)
    assert (backend.name, backend.precision) == ('torch', 'fp32')
    with pytest.raises(SiamTPNError, match='no backend runs here'):
        create_backend('auto', reference_model, 'bf16', 80, 256)
