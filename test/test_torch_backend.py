"""The torch backend's traced graphs are the eager network, bit for bit, and refuse other crop sizes."""
import numpy as np
import pytest
import torch

from siamtpn_core import SiamTPNError
from siamtpn_core.backends.torch_backend import normalize, TorchBackend
from siamtpn_core.models.config import PRESETS
from siamtpn_core.models.siamtpn import SiamTPN


@pytest.mark.parametrize('preset, sizes', [('official', (80, 320)), ('demo', (80, 256)), ('demo', (96, 288))])
def test_traced_graphs_are_bit_identical_to_eager(preset, sizes):
    torch.manual_seed(5)
    model = SiamTPN(PRESETS[preset]).eval()
    backend = TorchBackend(model, *sizes)
    rng = np.random.default_rng(5)
    template = rng.integers(0, 256, (sizes[0], sizes[0], 3), dtype=np.uint8)
    backend.set_template(template)
    with torch.no_grad():
        feature = model.features(normalize(template))
    assert torch.equal(backend.template_feature, feature)
    for _ in range(2):
        search = rng.integers(0, 256, (sizes[1], sizes[1], 3), dtype=np.uint8)
        cls, box = backend.search(search)
        with torch.no_grad():
            expected_cls, expected_box = model.track(normalize(search), feature)
        assert np.array_equal(cls, expected_cls[0].numpy()) and np.array_equal(box, expected_box[0].numpy())


def test_a_crop_of_another_size_is_refused():
    backend = TorchBackend(SiamTPN(PRESETS['demo']), 80, 256)
    with pytest.raises(SiamTPNError, match='built for 80x80'):
        backend.set_template(np.zeros((96, 96, 3), np.uint8))
    backend.set_template(np.zeros((80, 80, 3), np.uint8))
    with pytest.raises(SiamTPNError, match='built for 256x256'):
        backend.search(np.zeros((320, 320, 3), np.uint8))
