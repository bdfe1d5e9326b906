"""The AMX neck kernel against the reference neck, and the 'amx' backend against the fp32 reference."""
import ctypes
import os
import signal
import time
import warnings

import numpy as np
import pytest
import torch

from neck_tokens import lateral_tokens
from siamtpn_core import load_model, SiamTPNError
from siamtpn_core.backends import create_backend
from siamtpn_core.kernels import amx_neck
from siamtpn_core.kernels.build import load_library
from siamtpn_core.models.config import PRESETS
from siamtpn_core.models.siamtpn import SiamTPN

needs_amx = pytest.mark.skipif(not amx_neck.amx_available(),
                               reason=f'CPU lacks {", ".join(amx_neck.missing_flags())}')


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory, monkeypatch):
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path_factory.getbasetemp() / 'siamtpn_cache'))


def _lateral_tokens(model: SiamTPN, size: int):
    torch.manual_seed(1)
    return lateral_tokens(model, torch.randn(1, 3, size, size))


@needs_amx
@pytest.mark.parametrize('preset', ['official', 'demo'])
@pytest.mark.parametrize('size', [256, 320])  # 320: 400 tokens and 100 keys, neither a multiple of 32
def test_amx_neck_matches_the_reference_neck(preset, size):
    torch.manual_seed(0)
    model = SiamTPN(PRESETS[preset]).eval()
    tokens, sides, expected = _lateral_tokens(model, size)
    assert tuple(sides) == model.config.pyramid_sizes(size)  # what the backend builds the neck for
    out = amx_neck.AmxNeck(model.fpn, sides)(*tokens)
    relative = np.linalg.norm(out - expected) / np.linalg.norm(expected)
    # bf16 products: ~0.2 % relative error through the ten blocks
    assert relative < 5e-3 and np.abs(out - expected).max() < 0.05, (relative, np.abs(out - expected).max())


@needs_amx
def test_two_threads_compute_the_same_neck():
    torch.manual_seed(0)
    model = SiamTPN(PRESETS['official']).eval()
    tokens, sides, _ = _lateral_tokens(model, 320)
    alone = amx_neck.AmxNeck(model.fpn, sides)(*tokens)
    shared = amx_neck.AmxNeck(model.fpn, sides, threads=2)
    for _ in range(3):  # workers sleep between passes and wake for the next
        np.testing.assert_array_equal(shared(*tokens), alone)  # same products, split by columns and heads


@needs_amx
def test_a_forked_child_runs_the_neck_without_the_parents_workers():
    torch.manual_seed(0)
    model = SiamTPN(PRESETS['demo']).eval()
    tokens, sides, _ = _lateral_tokens(model, 256)
    neck = amx_neck.AmxNeck(model.fpn, sides, threads=2)
    expected = neck(*tokens)
    child = os.fork()
    if child == 0:  # the workers did not survive the fork: the child must compute alone, not wait
        os._exit(0 if np.array_equal(neck(*tokens), expected) else 1)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        pid, status = os.waitpid(child, os.WNOHANG)
        if pid:
            assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0
            return
        time.sleep(0.05)
    os.kill(child, signal.SIGKILL)
    os.waitpid(child, 0)
    pytest.fail('the forked child hung in the neck')


@needs_amx
def test_amx_neck_refuses_tokens_of_another_size():
    model = SiamTPN(PRESETS['demo']).eval()
    tokens, sides, _ = _lateral_tokens(model, 256)
    neck = amx_neck.AmxNeck(model.fpn, sides)
    with pytest.raises(SiamTPNError, match='built for 16x16'):
        neck(tokens[0], tokens[1][:200], tokens[2])


@needs_amx
def test_vector_gelu_and_exp_are_accurate():
    library = load_library(amx_neck.SOURCE, amx_neck.COMPILE_FLAGS)
    x = np.linspace(-12, 12, 160000, dtype=np.float32)
    out = np.empty_like(x)
    pointer = ctypes.c_void_p
    library.neck_gelu(pointer(x.ctypes.data), pointer(out.ctypes.data), x.size)
    exact = (torch.nn.functional.gelu(torch.from_numpy(x).double())).numpy()
    assert np.abs(out - exact).max() < 1e-4
    negative = np.linspace(-80, 0, 160000, dtype=np.float32)
    library.neck_exp(pointer(negative.ctypes.data), pointer(out.ctypes.data), negative.size)
    assert np.abs(out / np.exp(negative.astype(np.float64)) - 1).max() < 1e-5


def test_amx_backend_runs_openvino_on_a_cpu_without_amx(project_checkpoint, monkeypatch):
    pytest.importorskip('openvino')
    monkeypatch.setattr(amx_neck, 'cpu_flags', lambda: {'avx512f'})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        engine = create_backend('amx', load_model(str(project_checkpoint)), 'bf16', 80, 256)
    assert engine.name == 'openvino'
    assert any('amx_tile' in str(w.message) for w in caught)


@needs_amx
def test_a_failing_compiler_is_a_clear_error_and_openvino_runs(project_checkpoint, tmp_path, monkeypatch):
    pytest.importorskip('openvino')
    monkeypatch.setenv('SIAMTPN_CACHE', str(tmp_path))  # no build cached there
    monkeypatch.setenv('CC', 'false')
    with pytest.raises(SiamTPNError, match='compiling neck_amx.c failed'):
        load_library(amx_neck.SOURCE, amx_neck.COMPILE_FLAGS)
    with pytest.warns(RuntimeWarning, match='compiling neck_amx.c failed'):
        engine = create_backend('amx', load_model(str(project_checkpoint)), 'bf16', 80, 256)
    assert engine.name == 'openvino'
