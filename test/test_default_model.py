"""The shipped models and how they are made: pretrained backbones, the training crop, fine-tuning.

tracker_node on it, without weights: test_tracker_node_streams.py.
"""
import json

import numpy as np
import pytest
import torch

from conftest import SHARED, require
from siamtpn_core import Tracker
from siamtpn_core.checkpoint import load_state_dict, SHIPPED_MODELS
from siamtpn_core.errors import CheckpointError
from siamtpn_core.models.config import PRESETS
from siamtpn_core.models.pretrained import load_backbone_weights
from siamtpn_core.models.siamtpn import SiamTPN
from siamtpn_core.preprocessing import sample_target
from siamtpn_core.training.datasets import Got10k, Procedural
from siamtpn_core.training.losses import siamtpn_loss
from siamtpn_core.training.pairs import crop_pair_frame, PairProcessor, PairSettings, collate
from siamtpn_core.training.sampling import PairDataset
from siamtpn_core.training.trainer import Trainer, TrainSettings

PRETRAINED = SHARED / 'pretrained'
BACKBONES = {'demo': 'shufflenetv2_x0.5_imagenet.pth', 'official': 'nanodet_m_shufflenetv2_1.0x.pth'}


def _body(preset: str) -> torch.nn.Module:
    return SiamTPN(PRESETS[preset]).backbone.body


@pytest.mark.parametrize('preset', sorted(BACKBONES))
def test_shared_backbones_load_every_tensor(preset) -> None:
    path = require(PRETRAINED / BACKBONES[preset], 'pretrained ShuffleNetV2 backbone')
    body = _body(preset)
    report = load_backbone_weights(body, str(path))
    file_state = torch.load(path, map_location='cpu', weights_only=True)
    file_state = file_state.get('state_dict', file_state)
    prefix = 'backbone.' if report.layout == 'nanodet' else ''
    for key, value in body.state_dict().items():  # every tensor of the backbone now holds the file's
        assert torch.equal(value, file_state[prefix + key].to(value.dtype)), key
    assert report.loaded == 290
    left_out = {key.split('.')[0] for key in report.ignored}
    assert left_out == ({'fpn', 'head'} if preset == 'official' else {'conv5', 'fc'})


@pytest.mark.parametrize('preset, other', [('official', 'demo'), ('demo', 'official')])
def test_backbone_of_another_width_is_refused_and_nothing_loaded(preset, other) -> None:
    path = require(PRETRAINED / BACKBONES[other], 'pretrained ShuffleNetV2 backbone')
    body = _body(preset)
    before = {k: v.clone() for k, v in body.state_dict().items()}
    with pytest.raises(CheckpointError, match='mis-shaped') as error:
        load_backbone_weights(body, str(path))
    assert str(PRESETS[preset].stage_channels) in str(error.value)
    assert all(torch.equal(before[k], v) for k, v in body.state_dict().items())


def test_both_layouts_and_wrappers_load_without_shared(tmp_path) -> None:
    source = _body('demo')
    torch.manual_seed(1)
    for value in source.state_dict().values():
        if value.is_floating_point():
            value.copy_(torch.randn_like(value))
    flat = {**source.state_dict(), 'conv5.0.weight': torch.zeros(1024, 192, 1, 1),
            'fc.weight': torch.zeros(2)}
    nested = {'state_dict': {**{f'module.backbone.{k}': v for k, v in source.state_dict().items()},
                             'module.head.x': torch.zeros(1)}}
    for name, content, layout in (('flat.pth', flat, 'torchvision'), ('nested.pth', nested, 'nanodet')):
        torch.save(content, tmp_path / name)
        target = _body('demo')
        report = load_backbone_weights(target, str(tmp_path / name))
        assert report.layout == layout
        assert all(torch.equal(v, source.state_dict()[k]) for k, v in target.state_dict().items())


def test_unreadable_or_missing_backbone_file_names_the_path(tmp_path) -> None:
    bad = tmp_path / 'bad.pth'
    bad.write_bytes(b'not a checkpoint')
    for path in (bad, tmp_path / 'absent.pth'):
        with pytest.raises(CheckpointError, match=str(path)):
            load_backbone_weights(_body('demo'), str(path))


@pytest.mark.parametrize('box', [(200.0, 110.0, 60.0, 90.0), (3.5, 250.2, 40.0, 30.0),
                                 (430.0, 300.0, 55.0, 70.0)])
def test_training_crop_is_the_tracker_crop(box) -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (360, 480, 3), dtype=np.uint8)  # the last two boxes reach the edges
    box = np.array(box)
    for factor, size in ((5.0, 256), (1.5, 80)):
        crop, in_crop = crop_pair_frame(image, box, box, factor, size)
        tracker_crop = sample_target(image, box, factor, size)
        np.testing.assert_array_equal(crop, tracker_crop.patch)
        # The box's label in crop pixels maps back to the image as the tracker maps its output.
        scale = tracker_crop.resize_factor
        centre = box[:2] + box[2:] / 2
        side = size / scale
        label_centre = (in_crop[:2] + in_crop[2:] / 2) / scale + centre - side / 2
        np.testing.assert_allclose(label_centre, centre, atol=0.5 + 1e-9)  # the crop corner's rounding
        np.testing.assert_allclose(in_crop[2:], box[2:] * scale)


def test_short_finetune_from_the_pretrained_backbone_lowers_the_loss(tmp_path) -> None:
    train = require(SHARED / 'data' / 'train', 'real training tracks')
    backbone = require(PRETRAINED / BACKBONES['demo'], 'pretrained ShuffleNetV2 backbone')
    config = PRESETS['demo']
    settings = TrainSettings(output_dir=str(tmp_path), epochs=1, pairs_per_epoch=240, batch_size=8, lr=5e-4,
                             backbone_weights=str(backbone), backbone_frozen_epochs=1, seed=2, log_every=1)
    sources, ratios = [Got10k(str(train)), Procedural(seed=2)], [3.0, 1.0]
    trainer = Trainer(config, settings, sources, ratios)
    pair_settings = PairSettings(template_size=config.template_size, search_size=config.search_size)
    processor = PairProcessor(pair_settings, config.feature_size(config.search_size))
    held_out = PairDataset(sources, ratios, processor, 32, seed=99)
    batch = collate([held_out[i] for i in range(32)])

    def loss() -> float:
        trainer.model.eval()
        with torch.no_grad():
            return float(siamtpn_loss(*trainer.model(batch['template'], batch['search']), batch)['loss'])

    before = loss()
    trainer.train()
    after = loss()
    assert after < 0.8 * before, f'held-out loss {before:.3f} -> {after:.3f}'
    frozen = {k: v for k, v in trainer.model.state_dict().items() if k.startswith('backbone.')}
    pretrained = SiamTPN(config)
    load_backbone_weights(pretrained.backbone.body, str(backbone))
    assert all(torch.equal(v, pretrained.state_dict()[k]) for k, v in frozen.items()), \
        'the backbone moved in an epoch it was frozen for'


@pytest.mark.parametrize('name', sorted(SHIPPED_MODELS))
def test_the_shipped_models_are_small_load_and_carry_their_records(name) -> None:
    path = SHIPPED_MODELS[name]
    assert path.is_file(), f'{path} is missing'
    assert path.stat().st_size <= 20 * 2 ** 20
    state, config = load_state_dict(str(path))
    assert config and state
    record = json.loads(path.with_suffix('.json').read_text())
    assert record['model'] == path.name and record['config'] == json.loads(json.dumps(config))


def test_the_fast_model_searches_a_smaller_crop_at_the_default_models_pixels_per_target_side() -> None:
    default, fast = (Tracker.from_checkpoint(str(SHIPPED_MODELS[n])).config for n in ('default', 'fast'))
    assert fast.search_size < default.search_size
    assert fast.search_size / fast.search_factor == pytest.approx(default.search_size / default.search_factor)
    assert (fast.template_size, fast.template_factor) == (default.template_size, default.template_factor)
