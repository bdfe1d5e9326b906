"""int8 backends: close to fp32 on real crops, the quantized graph cached, the auto choice per CPU kind."""
import builtins

import numpy as np
import pytest

from conftest import require, SEQUENCES
from siamtpn_core import load_model, SiamTPNError
from siamtpn_core.backends import auto, create_backend
from siamtpn_core.backends.export import exported_graphs
from siamtpn_core.backends.export.calibration import CALIBRATION_DIGEST, calibration_crops
from siamtpn_core.backends.export import quantize
from siamtpn_core.backends.export.quantize import int8_search_graph
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.preprocessing import sample_target
from siamtpn_core.sequences import list_frames, read_groundtruth, read_rgb
from siamtpn_core.tracker import class_scores, decode_best_box, hanning_window

PACKAGES = {'onnxruntime': ('onnxruntime',), 'openvino': ('openvino', 'nncf')}
# Measured with the shipped model on 180 teacher-forced crops (the first 30 frames of each real sequence),
# calibrated on the procedural frames, on the AMX machine: the score maps' mean |int8 - fp32| 0.003
# (OpenVINO) and 0.005 (ONNX Runtime), largest 0.012 and 0.018; the best box (in crop units) moved by more
# than 0.1 in 3.3 % and 7.2 % of the crops, a median 0.007 and 0.012. The bounds leave room for other
# CPUs' kernels and a retrained default model.
MEAN_SCORE_ERROR = 0.01
BOX_AGREEMENT = 0.9


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path_factory.getbasetemp() / 'siamtpn_cache'))


@pytest.fixture(scope='module')
def default_model():
    return load_model(str(DEFAULT_MODEL))


def _needs(backend: str) -> None:
    for package in PACKAGES[backend]:
        pytest.importorskip(package, reason=f'int8 with {backend} needs the {package} package')


def _real_crops(size: int, per_sequence: int = 30):
    """Per real sequence: its template crop and teacher-forced search crops (evaluation data: never
    calibrated on)."""
    root = require(SEQUENCES, 'real sequences')
    folders = sorted(p for p in root.iterdir() if (p / 'groundtruth.txt').is_file())
    for folder in folders:
        truth = read_groundtruth(folder / 'groundtruth.txt')[:per_sequence + 1]
        frames = list_frames(folder)[:len(truth)]
        template = sample_target(read_rgb(frames[0]), truth[0], 1.5, 80).patch
        searches = [sample_target(read_rgb(frame), prior, 5.0, size).patch
                    for frame, prior in zip(frames[1:], truth) if prior is not None]
        yield template, searches


@pytest.mark.parametrize('backend', ['openvino', 'onnxruntime'])
def test_int8_outputs_stay_close_to_fp32_on_real_crops(default_model, backend):
    _needs(backend)
    size = default_model.config.search_size
    engines = [create_backend(backend, default_model, precision, 80, size) for precision in ('fp32', 'int8')]
    assert [e.precision for e in engines] == ['fp32', 'int8']
    window = hanning_window(default_model.config.feature_size(size))
    score_errors, box_moves = [], []
    for template, searches in _real_crops(size):
        for engine in engines:
            engine.set_template(template)
        for crop in searches:
            (cls32, box32), (cls8, box8) = (engine.search(crop) for engine in engines)
            score_errors.append(np.abs(class_scores(cls32) - class_scores(cls8)).mean())
            best32 = decode_best_box(cls32, box32, window, 0.01)[0]
            best8 = decode_best_box(cls8, box8, window, 0.01)[0]
            box_moves.append(np.abs(np.subtract(best32, best8)).max())
    assert len(score_errors) >= 100
    print(f'{backend}: mean |int8 - fp32| score {np.mean(score_errors):.4f}, largest '
          f'{np.max(score_errors):.4f}; best box moved > 0.1 in {np.mean(np.array(box_moves) >= 0.1):.1%}, '
          f'median {np.median(box_moves):.4f}')
    assert np.mean(score_errors) < MEAN_SCORE_ERROR, np.mean(score_errors)
    assert np.mean(np.array(box_moves) < 0.1) >= BOX_AGREEMENT, np.round(box_moves, 3)


@pytest.mark.parametrize('backend', ['openvino', 'onnxruntime'])
def test_the_int8_graph_is_quantized_once_then_taken_from_the_cache(project_checkpoint, tmp_path, monkeypatch,
                                                                    backend):
    _needs(backend)
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path))
    model = load_model(str(project_checkpoint))
    first = create_backend(backend, model, 'int8', 80, 256)
    assert first.quantized and first.precision == 'int8'
    again = create_backend(backend, model, 'int8', 80, 256)
    assert not again.quantized                                  # a node start reuses it
    exported = exported_graphs(model, 80, 256)
    path, built = int8_search_graph(exported, backend)
    assert not built
    with open(path, 'r+b') as handle:                           # a damaged entry is quantized again
        handle.seek(100)
        handle.write(b'\0' * 32)
    assert int8_search_graph(exported, backend)[1] is True
    other_size = create_backend(backend, model, 'int8', 80, 192)   # the crop sizes are in the key
    assert other_size.quantized
    for engine in (again, other_size):
        engine.set_template(np.zeros((80, 80, 3), np.uint8))
    cls, box = other_size.search(np.zeros((192, 192, 3), np.uint8))
    assert cls.shape == (144, 2) and box.shape == (144, 4)


def test_a_new_library_version_quantizes_again(project_checkpoint, tmp_path, monkeypatch):
    _needs('onnxruntime')
    import importlib.metadata
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path))
    exported = exported_graphs(load_model(str(project_checkpoint)), 80, 192)
    assert int8_search_graph(exported, 'onnxruntime')[1] is True
    real_version = importlib.metadata.version
    monkeypatch.setattr(importlib.metadata, 'version',
                        lambda name: real_version(name) + ('.other' if name == 'onnxruntime' else ''))
    assert int8_search_graph(exported, 'onnxruntime')[1] is True
    assert int8_search_graph(exported, 'onnxruntime')[1] is False


def _largest_int8_weight(path: str) -> int:
    import onnx
    from onnx import numpy_helper
    weights = [numpy_helper.to_array(t) for t in onnx.load(path).graph.initializer
               if t.data_type == onnx.TensorProto.INT8]
    assert weights, 'no int8 weights in the graph'
    return max(int(np.abs(w.astype(np.int32)).max()) for w in weights)


@pytest.mark.parametrize('flags, saturates', [({'avx2', 'fma'}, True), ({'avx2', 'avx512_vnni'}, False),
                                              ({'avx2', 'avx_vnni'}, False), ({'asimd'}, False)])
def test_int8_products_saturate_on_x86_without_vnni(monkeypatch, flags, saturates):
    monkeypatch.setattr(quantize, 'cpu_flags', lambda: flags)
    assert quantize.saturating_int8() is saturates


def test_onnxruntime_takes_7_bit_weights_where_int8_products_saturate(project_checkpoint, tmp_path,
                                                                      monkeypatch):
    """x86 without VNNI sums u8 x s8 pairs in int16: 8-bit weights overflow it, 7-bit ones do not."""
    _needs('onnxruntime')
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path))
    exported = exported_graphs(load_model(str(project_checkpoint)), 80, 192)
    largest = {}
    for flags in ({'avx2', 'fma'}, {'avx2', 'avx512_vnni'}):   # each CPU kind quantizes its own graph
        monkeypatch.setattr(quantize, 'cpu_flags', lambda: flags)
        path, built = int8_search_graph(exported, 'onnxruntime')
        assert built
        largest[quantize.saturating_int8()] = _largest_int8_weight(path)
    assert largest[True] <= 64 < largest[False], largest


def test_calibration_frames_are_generated_deterministically_without_reading_a_file(monkeypatch):
    def no_file(*args, **kwargs):
        raise AssertionError(f'calibration read a file: {args[:1]}')
    monkeypatch.setattr(builtins, 'open', no_file)
    monkeypatch.setattr(np, 'load', no_file)
    crops = calibration_crops(96, 192)
    again = calibration_crops(96, 192)
    monkeypatch.undo()
    assert len(crops.templates) >= 16 and len(crops.searches) >= 32
    assert all(c.shape == (96, 96, 3) for c in crops.templates) and crops.searches[0].shape == (192, 192, 3)
    assert set(crops.search_tracks) == set(range(len(crops.templates)))
    assert all(np.std(crop) > 10 for crop in crops.searches)       # pictures, not blanks
    assert all(np.array_equal(a, b) for a, b in zip(crops.templates + crops.searches,
                                                    again.templates + again.searches))
    assert len({crop.tobytes() for crop in crops.searches}) == len(crops.searches)
    assert len(CALIBRATION_DIGEST) == 64


def test_int8_without_nncf_names_the_packages(project_checkpoint, monkeypatch, tmp_path):
    _needs('openvino')
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path))
    real_import = builtins.__import__

    def without_nncf(name, *args, **kwargs):
        if name == 'nncf' or name.startswith('nncf.'):
            raise ImportError('No module named nncf', name='nncf')
        return real_import(name, *args, **kwargs)
    monkeypatch.setattr(builtins, '__import__', without_nncf)
    with pytest.raises(SiamTPNError, match='pip install openvino nncf'):
        create_backend('openvino', load_model(str(project_checkpoint)), 'int8', 80, 192)


@pytest.mark.parametrize('flags, machine, kind', [
    ({'avx2', 'avx512f', 'avx512_vnni', 'amx_tile', 'amx_bf16', 'amx_int8'}, 'x86_64', 'x86-amx'),
    ({'avx2', 'avx512f', 'avx512_vnni', 'avx512_bf16'}, 'x86_64', 'x86-avx512'),
    ({'avx2', 'avx512f', 'avx512_vnni'}, 'x86_64', 'x86-avx512-vnni'),
    ({'avx2', 'fma'}, 'x86_64', 'x86-avx2'),
    ({'sse4_2'}, 'x86_64', 'other'),
    (set(), 'aarch64', 'other')])
def test_cpu_kind_from_the_flags(monkeypatch, flags, machine, kind):
    monkeypatch.setattr(auto, 'cpu_flags', lambda: flags)
    monkeypatch.setattr(auto.platform, 'machine', lambda: machine)
    assert auto.cpu_kind().name == kind
    assert auto.cpu_kind().reason


def _runs(backend: str) -> bool:
    try:
        for package in PACKAGES.get(backend, ()):
            __import__(package)
    except ImportError:
        return False
    return True


def test_auto_takes_the_first_entry_of_this_cpu_kinds_order(project_checkpoint):
    kind = auto.cpu_kind()
    model = load_model(str(project_checkpoint))
    engine = create_backend('auto', model, 'auto', 80, 192)
    first = next((name, precision) for name, precision in kind.order
                 if _runs(name) and (name != 'amx' or auto_amx()))
    assert engine.name == first[0]
    assert engine.precision == first[1] or first[1] == 'bf16'      # bf16 runs fp32 where the CPU lacks it
    if _runs('openvino'):
        chosen = auto.fastest_precision('openvino', kind)
        runs = create_backend('openvino', model, 'auto', 80, 192).precision
        assert runs == chosen or (chosen, runs) == ('bf16', 'fp32')    # bf16 runs fp32 where the CPU lacks it


def test_auto_never_runs_bf16_where_the_cpu_has_no_bf16_instructions(project_checkpoint):
    """OpenVINO emulates bf16 on AVX-512 without avx512_bf16 (15x slower than fp32 on an Intel Xeon)."""
    _needs('openvino')
    if {'avx512_bf16', 'amx_bf16'} & auto.cpu_flags():
        pytest.skip('this CPU has bf16 instructions')
    model = load_model(str(project_checkpoint))
    assert create_backend('auto', model, 'auto', 80, 192).precision != 'bf16'
    assert create_backend('openvino', model, 'auto', 80, 192).precision != 'bf16'


def auto_amx() -> bool:
    from siamtpn_core.kernels.amx_neck import amx_available
    return amx_available()


def test_auto_picks_int8_where_the_table_says_it_is_faster(project_checkpoint, monkeypatch):
    _needs('openvino')
    import siamtpn_core.backends as backends
    measured = auto.CpuKind('test-kind', (('openvino', 'int8'), ('openvino', 'fp32')), 'int8 1.5x fp32')
    monkeypatch.setattr(backends, 'cpu_kind', lambda: measured)
    model = load_model(str(project_checkpoint))
    engine = create_backend('auto', model, 'auto', 80, 192)
    assert (engine.name, engine.precision) == ('openvino', 'int8')
    assert create_backend('openvino', model, 'auto', 80, 192).precision == 'int8'
    assert create_backend('auto', model, 'fp32', 80, 192).precision == 'fp32'


def test_the_avx2_kind_runs_fp32_and_still_honours_an_explicit_bf16(project_checkpoint, monkeypatch):
    _needs('openvino')
    import siamtpn_core.backends as backends
    kind = auto.KINDS['x86-avx2']
    assert all(precision == 'fp32' for _, precision in kind.order)   # no AVX2-only CPU has bf16
    monkeypatch.setattr(backends, 'cpu_kind', lambda: kind)
    model = load_model(str(project_checkpoint))
    assert create_backend('auto', model, 'auto', 80, 192).name == 'openvino'
    assert auto.fastest_precision('openvino', kind) == 'fp32'
    assert create_backend('auto', model, 'bf16', 80, 192).name == 'openvino'  # bf16 where it runs, else fp32


def test_explicit_int8_is_honoured_where_the_table_does_not_choose_it(project_checkpoint, monkeypatch):
    _needs('openvino')
    import siamtpn_core.backends as backends
    monkeypatch.setattr(backends, 'cpu_kind', lambda: auto.KINDS['other'])
    model = load_model(str(project_checkpoint))
    assert create_backend('auto', model, 'auto', 80, 192).precision != 'int8'
    engine = create_backend('auto', model, 'int8', 80, 192)
    assert (engine.name, engine.precision) == ('openvino', 'int8')
