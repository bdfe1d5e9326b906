"""Distillation from NanoTrack v2: grid mapping and loss by hand, the real teacher on a scene made here."""
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from conftest import require, SHARED
from siamtpn_core.cli.train import main as train
from siamtpn_core.training.datasets import FramePair, Procedural
from siamtpn_core.training.losses import distillation_loss, LossWeights, siamtpn_loss
from siamtpn_core.training.pairs import crop_pair_frame, grid_labels, PairProcessor, PairSettings
from siamtpn_core.training.teacher import NanoTrackTeacher, resample_indices
from siamtpn_core.training.trainer import latest_checkpoint, Trainer, TrainSettings
from test_training import TINY

TEACHER = SHARED / 'peers' / 'nanotrack_v2'
SIDE = 48


@pytest.fixture(scope='module')
def teacher() -> NanoTrackTeacher:
    return NanoTrackTeacher(str(require(TEACHER, 'the NanoTrack v2 teacher')))


def _scene(x: int, y: int, seed: int = 0) -> np.ndarray:
    """A smooth grey-green background with a bright checkered object whose top-left corner is (x, y)."""
    rng = np.random.default_rng(seed)
    image = cv2.GaussianBlur(rng.integers(0, 120, (360, 480, 3), dtype=np.uint8), (9, 9), 0)
    item = np.full((SIDE, SIDE, 3), (230, 60, 40), np.uint8)
    item[(np.add.outer(np.arange(SIDE), np.arange(SIDE)) // 12) % 2 == 0] = (250, 220, 30)
    image[y:y + SIDE, x:x + SIDE] = item
    return image


def test_student_points_map_onto_the_teacher_cells_by_hand() -> None:
    # Point j sits at (j + 0.5) * 255 / 16 px of the 255 px crop; cell i at 16 (i - 8) px from pixel 127.
    indices = resample_indices(16, 16)
    assert indices[0] == pytest.approx(8 + (255 / 32 - 127) / 16)
    np.testing.assert_allclose(np.diff(indices), 255 / 256)
    assert resample_indices(8, 16)[4] == pytest.approx(8 + (255 * 4.5 / 8 - 127) / 16)


def test_distillation_loss_is_least_where_the_student_agrees_and_ignores_untrusted_samples() -> None:
    teacher = torch.tensor([[0.9, 0.2, 0.5, 0.1], [0.3, 0.3, 0.3, 0.3]])
    agreeing = torch.stack([torch.zeros(2, 4), torch.logit(teacher)], dim=-1).requires_grad_(True)
    distilled = torch.tensor([True, False])
    loss = distillation_loss(agreeing, teacher, distilled)
    loss.backward()
    assert float(agreeing.grad.abs().max()) < 1e-6  # the soft target's minimum
    entropy = -(teacher[0] * teacher[0].log() + (1 - teacher[0]) * (1 - teacher[0]).log()).mean()
    assert float(loss) == pytest.approx(float(entropy), abs=1e-6)
    other = teacher.clone()
    other[1] = 0.99
    assert float(distillation_loss(agreeing, other, distilled)) == pytest.approx(float(loss))
    flat = torch.zeros(2, 4, 2, requires_grad=True)
    none = distillation_loss(flat, teacher, torch.tensor([False, False]))
    assert float(none) == 0.0 and none.requires_grad


def test_the_teacher_term_joins_the_loss_only_with_its_weight() -> None:
    grid = 4
    positive, inside = grid_labels(np.array([0.25, 0.25, 0.75, 0.75]), grid, 0.01)
    batch = {'positive': torch.from_numpy(positive)[None], 'inside': torch.from_numpy(inside)[None],
             'box': torch.tensor([[0.25, 0.25, 0.75, 0.75]]), 'teacher': torch.full((1, 16), 0.9),
             'distilled': torch.tensor([True])}
    logits, ltrb = torch.zeros(1, 16, 2), torch.full((1, 16, 4), 0.2)
    plain = siamtpn_loss(logits, ltrb, batch)
    assert 'distill' not in plain
    weighted = siamtpn_loss(logits, ltrb, batch, LossWeights(distill=2.0))
    assert float(weighted['distill']) == pytest.approx(np.log(2))  # flat logits: ln 2 against any target
    assert float(weighted['loss']) == pytest.approx(float(plain['loss']) + 2.0 * np.log(2), abs=1e-5)


@pytest.mark.parametrize('offset', [(0, 0), (56, -32), (-72, 40)])
def test_the_real_teacher_peaks_on_the_target_of_a_student_crop(teacher, offset) -> None:
    template_box = np.array([200.0, 150.0, SIDE, SIDE])
    template = teacher.template_crop(_scene(200, 150), template_box)
    assert template.shape == (127, 127, 3)
    x, y = 200 + offset[0] // 2, 150 + offset[1] // 2
    box = np.array([x, y, SIDE, SIDE], np.float64)
    centred_on = np.array([200.0, 150.0, SIDE, SIDE])  # the crop stays where the target was
    search, in_crop = crop_pair_frame(_scene(x, y, seed=1), centred_on, box, 5.0, 256)
    foreground = teacher.foreground(template, search, 16).reshape(16, 16)
    row, column = np.unravel_index(int(foreground.argmax()), foreground.shape)
    centre = (in_crop[:2] + in_crop[2:] / 2) / 16 - 0.5  # the box centre in grid cells
    assert abs(column - centre[0]) <= 1.0 and abs(row - centre[1]) <= 1.0, (row, column, centre)
    assert foreground.max() > 0.8 and np.median(foreground) < 0.1


def test_processor_trusts_the_teacher_on_positives_only(teacher) -> None:
    box = np.array([200.0, 150.0, SIDE, SIDE])
    processor = PairProcessor(PairSettings(search_size=256, center_jitter=1.0, blur_probability=0.0), 16,
                              teacher)
    rng = np.random.default_rng(0)
    positive = processor(FramePair(_scene(200, 150), box, _scene(210, 140, seed=2), box + [10, -10, 0, 0],
                                   'scene'), rng)
    assert positive['teacher'].shape == (256,) and bool(positive['distilled'])
    assert bool(positive['inside'][int(positive['teacher'].argmax())])
    negative = processor(FramePair(_scene(200, 150), box, _scene(210, 140, seed=2), box, 'scene',
                                   negative=True), rng)
    assert not bool(negative['distilled']) and not negative['positive'].any()
    assert negative['teacher'].shape == (256,) and not negative['teacher'].any()


def test_training_with_the_teacher_logs_and_records_its_term(teacher, tmp_path) -> None:
    settings = TrainSettings(output_dir=str(tmp_path), epochs=1, pairs_per_epoch=16, batch_size=8, lr=1e-3,
                             log_every=1, seed=3, teacher_dir=teacher.directory)
    settings.loss_weights = LossWeights(distill=5.0)
    trainer = Trainer(TINY, settings, [Procedural(seed=5)], [1.0])
    trainer.train()
    assert all(r['distill'] > 0 for r in trainer.history)
    header, *rows = (tmp_path / 'train_log.csv').read_text().splitlines()
    assert 'distill' in header.split(',') and len(rows) == 2
    state = torch.load(latest_checkpoint(str(tmp_path)), weights_only=True)
    assert state['loss_weights']['distill'] == 5.0
    assert state['train_settings']['teacher_dir'] == teacher.directory


def test_train_refuses_a_missing_teacher_folder_by_name(tmp_path: Path, capsys) -> None:
    folder = tmp_path / 'no_teacher'
    assert train(['--model', 'demo', '--data', 'procedural:1', '--teacher', str(folder),
                  '--output', str(tmp_path / 'run')]) == 2
    message = capsys.readouterr().err
    assert 'teacher files missing' in message and str(folder / 'nanotrack_backbone_sim.onnx') in message
