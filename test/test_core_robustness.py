"""Bad input to siamtpn_core raises clear ValueErrors and leaves the tracker usable."""
import os
import pathlib
import warnings
import zipfile

import cv2
import numpy as np
import pytest
import torch

from siamtpn_core import (CheckpointError, InvalidBoxError, InvalidImageError, NotInitializedError,
                          SiamTPNConfig, Tracker)
from siamtpn_core.preprocessing import crop_square, sample_target
from siamtpn_core.tracker import class_scores, TrackState

IMAGE = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
BOX = (100.0, 80.0, 40.0, 60.0)


@pytest.fixture(scope='module')
def tracker(project_checkpoint) -> Tracker:
    return Tracker.from_checkpoint(str(project_checkpoint), threads=1)


def test_track_before_init_is_refused(project_checkpoint) -> None:
    fresh = Tracker.from_checkpoint(str(project_checkpoint))
    with pytest.raises(NotInitializedError, match='before init'):
        fresh.track(IMAGE)


@pytest.mark.parametrize('image, message', [
    (IMAGE.astype(np.float32), 'uint8'),
    (IMAGE[:, :, :1], 'HxWx3'),
    (IMAGE[:, :, 0], 'HxWx3'),
    (np.zeros((0, 10, 3), np.uint8), 'empty'),
    ([[1, 2, 3]], 'numpy array'),
])
def test_bad_images_are_refused_and_tracker_stays_usable(tracker, image, message) -> None:
    tracker.init(IMAGE, BOX)
    with pytest.raises(InvalidImageError, match=message):
        tracker.track(image)
    with pytest.raises(InvalidImageError, match=message):
        tracker.init(image, BOX)
    assert tracker.state is TrackState.TRACKING
    assert len(tracker.track(IMAGE).box_xywh) == 4


@pytest.mark.parametrize('box, message', [
    ((np.nan, 1, 10, 10), 'not finite'),
    ((1, 1, np.inf, 10), 'not finite'),
    ((1, 1, 0, 10), 'positive'),
    ((1, 1, 10, -5), 'positive'),
    ((400, 300, 10, 10), 'outside'),
    ((-50, -50, 20, 20), 'outside'),
    ((1, 2, 3), '4 numbers'),
])
def test_bad_boxes_are_refused_and_previous_target_kept(tracker, box, message) -> None:
    tracker.init(IMAGE, BOX)
    before = tracker.box_xywh
    with pytest.raises(InvalidBoxError, match=message):
        tracker.init(IMAGE, box)
    with pytest.raises(InvalidBoxError, match=message):
        tracker.track(IMAGE, prior_xywh=box)
    assert tracker.box_xywh == before
    tracker.track(IMAGE)


def test_errors_are_value_errors() -> None:
    for error in (CheckpointError, InvalidBoxError, InvalidImageError, NotInitializedError):
        assert issubclass(error, ValueError)


def test_missing_truncated_and_foreign_checkpoints(tmp_path: pathlib.Path, project_checkpoint) -> None:
    with pytest.raises(CheckpointError, match='not found'):
        Tracker.from_checkpoint(str(tmp_path / 'nope.pth'))
    truncated = tmp_path / 'truncated.pth'
    truncated.write_bytes(project_checkpoint.read_bytes()[:50_000])
    with pytest.raises(CheckpointError, match='truncated|unreadable'):
        Tracker.from_checkpoint(str(truncated))
    foreign = tmp_path / 'foreign.pth'
    torch.save({'fc.weight': torch.zeros(3, 3)}, foreign)
    with pytest.raises(CheckpointError, match='missing') as info:
        Tracker.from_checkpoint(str(foreign))
    assert 'unexpected keys: fc.weight' in str(info.value)
    text = tmp_path / 'notes.txt'
    text.write_text('hello')
    with pytest.raises(CheckpointError, match='not a torch checkpoint'):
        Tracker.from_checkpoint(str(text))


def test_misshaped_keys_are_listed(tmp_path: pathlib.Path) -> None:
    from siamtpn_core.checkpoint import save_checkpoint
    from siamtpn_core.models.siamtpn import SiamTPN
    state = SiamTPN().state_dict()
    state['head.cls_head.2.weight'] = torch.zeros(3, 96, 1, 1)
    path = tmp_path / 'bad_shape.pt'
    save_checkpoint(str(path), state, {})
    with pytest.raises(CheckpointError, match=r'mis-shaped keys: head.cls_head.2.weight: checkpoint \(3, 96'):
        Tracker.from_checkpoint(str(path))


class _RunsCode:
    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f'touch {self.marker}',))


def test_crafted_pickle_is_refused_without_running_code(tmp_path: pathlib.Path) -> None:
    marker = tmp_path / 'pwned'
    path = tmp_path / 'evil.pth.tar'
    torch.save({'net': {'w': torch.zeros(1)}, 'payload': _RunsCode(marker)}, path)
    with pytest.raises(CheckpointError, match=r'refusing to load.*(os|posix)\.system'):
        Tracker.from_checkpoint(str(path))
    assert not marker.exists()
    # The payload is really there: the plain pickle module would run it.
    with zipfile.ZipFile(path) as archive:
        data = archive.read(next(n for n in archive.namelist() if n.endswith('data.pkl')))
    assert b'system' in data and b'touch' in data


def test_official_pickled_objects_become_inert_placeholders(reference_checkpoint) -> None:
    from siamtpn_core.checkpoint import _torch_load, Placeholder
    raw = _torch_load(str(reference_checkpoint))
    assert isinstance(raw['settings'], Placeholder)
    assert raw['settings'].qualified_name == 'lib.train.admin.settings.Settings'
    assert len(raw['net']) == 508


def test_crop_reproduces_official_edge_quirk() -> None:
    image = np.full((50, 60, 3), 200, np.uint8)
    crop = sample_target(image, (40, 30, 20, 20), 1.0, 20)  # crop reaches the right and bottom edges
    assert crop.patch[-1].max() == 0 and crop.patch[:, -1].max() == 0
    assert crop.patch[:-1, :-1].min() == 200


def _padded_crop(image: np.ndarray, box, factor: float, size: int) -> np.ndarray:
    """The official crop as written: slice, pad (one pixel too wide on the far sides), resize."""
    x1, y1, side = crop_square(box, factor)
    x2, y2 = x1 + side, y1 + side
    height, width = image.shape[:2]
    left, top = max(0, -x1), max(0, -y1)
    right, bottom = max(x2 - width + 1, 0), max(y2 - height + 1, 0)
    inner = image[y1 + top:y2 - bottom, x1 + left:x2 - right]
    if inner.size == 0:
        return np.zeros((size, size, 3), np.uint8)
    return cv2.resize(cv2.copyMakeBorder(inner, top, bottom, left, right, cv2.BORDER_CONSTANT, value=0),
                      (size, size))


def test_crop_equals_the_official_slice_pad_resize_bit_for_bit() -> None:
    rng = np.random.default_rng(11)
    image = rng.integers(0, 256, (180, 320, 3), dtype=np.uint8)
    inside = 0
    for _ in range(300):
        w, h = rng.uniform(2, 120, 2)
        box = (rng.uniform(-60, 330), rng.uniform(-60, 190), w, h)
        x1, y1, side = crop_square(box, 2.0)
        inside += x1 >= 0 and y1 >= 0 and x1 + side < 320 and y1 + side < 180
        expected = _padded_crop(image, box, 2.0, 64)
        np.testing.assert_array_equal(sample_target(image, box, 2.0, 64).patch, expected)
    assert inside > 30  # the unpadded path was taken too


def test_class_scores_are_the_softmax_of_the_logits_and_saturate() -> None:
    logits = np.random.default_rng(2).normal(0, 4, (256, 2)).astype(np.float32)
    logits[:2] = [[1000, -1000], [-1000, 1000]]
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        scores = class_scores(logits)
    expected = torch.softmax(torch.from_numpy(logits), dim=1)[:, 1].numpy()
    np.testing.assert_allclose(scores, expected, atol=1e-6, rtol=0)
    assert scores[0] < 1e-30 and scores[1] == 1.0


def test_other_search_sizes_follow_the_feature_map(project_checkpoint) -> None:
    tracker = Tracker.from_checkpoint(str(project_checkpoint), search_size=256)
    assert SiamTPNConfig().feature_size(256) == 16 and tracker._window.size == 256
    tracker.init(IMAGE, BOX)
    result = tracker.track(IMAGE)
    assert 0.0 <= result.score <= 1.0 and all(np.isfinite(result.box_xywh))


def test_a_checkpoint_gives_the_tracker_the_crops_it_was_trained_with(tmp_path) -> None:
    """The fast model's smaller search crop keeps the default's pixels per target side (context 3.75)."""
    from dataclasses import asdict, replace
    from siamtpn_core.checkpoint import save_checkpoint
    from siamtpn_core.models.config import PRESETS
    from siamtpn_core.models.siamtpn import SiamTPN
    config = replace(PRESETS['demo'], search_size=192, search_factor=3.75)
    path = str(tmp_path / 'fast.pt')
    save_checkpoint(path, SiamTPN(config).state_dict(), asdict(config))
    tracker = Tracker.from_checkpoint(path)
    assert (tracker.config.search_size, tracker.config.search_factor) == (192, 3.75)
    assert (tracker.config.template_size, tracker.config.template_factor) == (80, 1.5)
    assert Tracker.from_checkpoint(path, search_factor=4.0).config.search_factor == 4.0   # told otherwise
    tracker.init(IMAGE, BOX)
    assert np.isfinite(tracker.track(IMAGE).box_xywh).all()


def test_lost_after_weak_frames_and_recovery(project_checkpoint) -> None:
    tracker = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=1.01, lost_after_frames=2)
    tracker.init(IMAGE, BOX)
    states = [tracker.track(IMAGE).state for _ in range(3)]
    assert states == [TrackState.TRACKING, TrackState.LOST, TrackState.LOST]
    tracker.config = type(tracker.config)(score_threshold=0.0, lost_after_frames=2)
    result = tracker.track(IMAGE)
    assert result.state is TrackState.TRACKING and result.recovered


def test_warp_crop_is_close_to_the_official_crop_and_keeps_its_edge_quirk() -> None:
    from siamtpn_core.preprocessing import sample_target, sample_target_warp
    rng = np.random.default_rng(5)
    image = cv2.GaussianBlur(rng.integers(0, 256, (240, 320, 3), dtype=np.uint8), (7, 7), 0)
    for box in [(100, 80, 40, 30), (290, 210, 25, 25), (-10, -5, 30, 30), (20, 20, 200, 150)]:
        official, warped = sample_target(image, box, 5.0, 256), sample_target_warp(image, box, 5.0, 256)
        assert warped.resize_factor == official.resize_factor
        difference = np.abs(official.patch.astype(int) - warped.patch.astype(int))
        assert difference.mean() < 0.5, (box, difference.mean())
    # The crop reaches the right/bottom edge: the image's last column/row is black in both.
    image[:, -1] = 255
    image[-1, :] = 255
    box = (300, 220, 20, 20)
    for crop in (sample_target(image, box, 2.0, 40), sample_target_warp(image, box, 2.0, 40)):
        assert crop.patch[:, -12:].max() < 200 and crop.patch[-12:, :].max() < 200


def test_unknown_crop_method_is_refused(project_checkpoint) -> None:
    with pytest.raises(ValueError, match='crop must be one of official, warp'):
        Tracker.from_checkpoint(str(project_checkpoint), crop='nearest')
