"""The AVX2 neck kernel against the reference neck and the official outputs; the 'avx2' backend's refusals."""
import ctypes
import warnings

import numpy as np
import pytest
import torch

from conftest import require, SEQUENCES
from neck_tokens import lateral_tokens
from siamtpn_core import load_model, SiamTPNError, Tracker
from siamtpn_core.backends import create_backend
from siamtpn_core.backends.torch_backend import normalize
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.errors import KernelUnavailableError
from siamtpn_core.kernels import avx2_neck
from siamtpn_core.kernels.build import load_library
from siamtpn_core.models.config import PRESETS
from siamtpn_core.models.siamtpn import SiamTPN
from siamtpn_core.sequences import list_frames, read_groundtruth, read_rgb
from siamtpn_core.tracker import class_scores

needs_avx2 = pytest.mark.skipif(not avx2_neck.avx2_available(),
                                reason=f'CPU lacks {", ".join(avx2_neck.missing_flags())}')


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path_factory.getbasetemp() / 'siamtpn_cache'))


@needs_avx2
@pytest.mark.parametrize('preset', ['official', 'demo'])
@pytest.mark.parametrize('size', [256, 320])  # 320: 400 tokens and 100 keys, neither a multiple of 6 or 16
def test_avx2_neck_matches_the_reference_neck(preset, size):
    torch.manual_seed(0)
    model = SiamTPN(PRESETS[preset]).eval()
    torch.manual_seed(1)
    tokens, sides, expected = lateral_tokens(model, torch.randn(1, 3, size, size))
    assert tuple(sides) == model.config.pyramid_sizes(size)
    neck = avx2_neck.Avx2Neck(model.fpn, sides)
    first = neck(*tokens)
    # fp32 throughout: only the order of the sums differs from torch's (measured: ~7e-6 at most)
    assert np.abs(first - expected).max() < 5e-5, np.abs(first - expected).max()
    np.testing.assert_array_equal(neck(*tokens), first)  # the workspace carries nothing between frames


@needs_avx2
@pytest.mark.parametrize('branch', ['search', 'template'])
def test_avx2_neck_reproduces_the_official_neck(reference_dir, reference_checkpoint, branch):
    """The official checkpoint on the official crops: the kernel's neck against the official one's output."""
    ref = np.load(reference_dir / 'network_io.npz')
    model = load_model(str(reference_checkpoint))
    tokens, sides, _ = lateral_tokens(model, normalize(ref[f'{branch}_crop_rgb']))
    out = avx2_neck.Avx2Neck(model.fpn, sides)(*tokens)
    expected = ref[f'{branch}_neck'][0].reshape(out.shape[1], -1).T
    np.testing.assert_allclose(out, expected, atol=1e-4)  # what the torch reference itself meets


@needs_avx2
def test_avx2_backend_tracks_real_frames_as_the_torch_reference():
    """The default model, teacher-forced on a real sequence: score maps and boxes as torch fp32's."""
    folder = require(SEQUENCES / 'uav_boat1', 'sequence uav_boat1')
    boxes = read_groundtruth(folder / 'groundtruth.txt')[:12]
    frames = [read_rgb(p) for p in list_frames(folder)[:len(boxes)]]
    trackers = [Tracker.from_checkpoint(str(DEFAULT_MODEL), backend=name, precision='fp32')
                for name in ('torch', 'avx2')]
    assert trackers[1].backend.name == 'avx2'
    for tracker in trackers:
        tracker.init(frames[0], boxes[0])
    for prior, frame in zip(boxes, frames[1:]):
        results = [tracker.track(frame, prior_xywh=prior) for tracker in trackers]
        maps = [class_scores(tracker.head_outputs[0]) for tracker in trackers]
        assert np.abs(maps[0] - maps[1]).max() < 1e-4
        np.testing.assert_allclose(results[1].box_xywh, results[0].box_xywh, atol=0.01)


@needs_avx2
def test_avx2_neck_refuses_tokens_of_another_size():
    model = SiamTPN(PRESETS['demo']).eval()
    tokens, sides, _ = lateral_tokens(model, torch.zeros(1, 3, 256, 256))
    neck = avx2_neck.Avx2Neck(model.fpn, sides)
    with pytest.raises(SiamTPNError, match='AVX2 neck was built for 16x16'):
        neck(tokens[0], tokens[1][:200], tokens[2])


def test_avx2_neck_refuses_heads_it_cannot_hold():
    model = SiamTPN(PRESETS['demo']).eval()  # 96 wide, 4 heads of 24: runs; 5 heads of ~19 would not
    model.fpn.rpn[0].block_l4_1.attn.heads = 5
    with pytest.raises(KernelUnavailableError, match='head widths in multiples of 8'):
        avx2_neck.Avx2Neck(model.fpn, model.config.pyramid_sizes(256))


@needs_avx2
def test_vector_gelu_and_exp_are_accurate():
    library = avx2_neck.build_library()
    x = np.linspace(-12, 12, 160000, dtype=np.float32)
    out = np.empty_like(x)
    pointer = ctypes.c_void_p
    library.neck_gelu(pointer(x.ctypes.data), pointer(out.ctypes.data), x.size)
    exact = torch.nn.functional.gelu(torch.from_numpy(x).double()).numpy()
    assert np.abs(out - exact).max() < 2e-6
    negative = np.linspace(-80, 10, 160000, dtype=np.float32)
    library.neck_exp(pointer(negative.ctypes.data), pointer(out.ctypes.data), negative.size)
    assert np.abs(out / np.exp(negative.astype(np.float64)) - 1).max() < 5e-7


@pytest.mark.parametrize('flags, missing', [({'avx2'}, 'fma'), ({'fma', 'sse4_2'}, 'avx2'),
                                            (set(), 'avx2 and fma')])
def test_a_cpu_without_avx2_or_fma_is_refused_with_the_reason(monkeypatch, flags, missing):
    monkeypatch.setattr(avx2_neck, 'cpu_flags', lambda: flags)
    with pytest.raises(KernelUnavailableError, match=f'needs a CPU with {missing}$'):
        avx2_neck.load_kernel()


def test_avx2_backend_runs_openvino_on_a_cpu_without_fma(project_checkpoint, monkeypatch):
    pytest.importorskip('openvino')
    monkeypatch.setattr(avx2_neck, 'cpu_flags', lambda: {'avx2'})
    with pytest.warns(RuntimeWarning, match="'avx2' cannot run here .*needs a CPU with fma"):
        engine = create_backend('avx2', load_model(str(project_checkpoint)), 'fp32', 80, 256)
    assert (engine.name, engine.precision) == ('openvino', 'fp32')


@needs_avx2
def test_a_failing_compiler_is_a_clear_error_and_openvino_runs(project_checkpoint, tmp_path, monkeypatch):
    pytest.importorskip('openvino')
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path))  # no build cached there
    monkeypatch.setenv('CC', 'false')
    with pytest.raises(SiamTPNError, match='compiling neck_avx2.c failed'):
        load_library(avx2_neck.SOURCE, avx2_neck.COMPILE_FLAGS)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        engine = create_backend('avx2', load_model(str(project_checkpoint)), 'fp32', 80, 256)
    assert engine.name == 'openvino'
    assert any('compiling neck_avx2.c failed' in str(w.message) for w in caught)
