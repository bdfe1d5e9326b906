"""siamtpn_core against what the official SiamTPN implementation computes (../shared/reference)."""
import json

import cv2
import numpy as np
import pytest
import torch

from conftest import SEQUENCES, require
from siamtpn_core import SiamTPN, Tracker, load_model
from siamtpn_core.backends.torch_backend import normalize


def read_rgb(path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


@pytest.fixture(scope='module')
def tracker(reference_checkpoint) -> Tracker:
    return Tracker.from_checkpoint(str(reference_checkpoint), threads=1)


def test_parameter_counts_match_the_paper() -> None:
    model = SiamTPN()
    assert sum(p.numel() for p in model.parameters()) == 6_171_854
    assert model.used_parameter_count() == 4_242_638


def test_every_intermediate_matches_official(reference_dir, reference_checkpoint) -> None:
    ref = np.load(reference_dir / 'network_io.npz')
    model = load_model(str(reference_checkpoint))
    with torch.no_grad():
        for branch in ('template', 'search'):
            net_input = normalize(ref[f'{branch}_crop_rgb'])
            np.testing.assert_allclose(net_input.numpy(), ref[f'{branch}_input'], atol=1e-6)
            stages = model.pyramid(net_input)
            for name in ('p3', 'p4', 'p5', 'neck'):
                np.testing.assert_allclose(stages[name].numpy(), ref[f'{branch}_{name}'], atol=1e-4,
                                           err_msg=f'{branch} {name}')
        cls, box = model.track(torch.from_numpy(ref['search_input']), torch.from_numpy(ref['template_neck']))
    np.testing.assert_allclose(cls[0].numpy(), ref['cls_logits'], atol=1e-4)
    np.testing.assert_allclose(box.numpy(), ref['box_ltrb'], atol=1e-4)


def test_tracker_trace_reproduces_raw_maps_and_states(reference_dir, tracker) -> None:
    trace = json.loads((reference_dir / 'tracker_trace.json').read_text())
    heads = np.load(reference_dir / 'tracker_head_outputs.npz')
    frames = require(SEQUENCES / trace['sequence'] / 'img', f"sequence {trace['sequence']}")
    tracker.init(read_rgb(frames / '000001.jpg'), trace['init_bbox_xywh'])
    np.testing.assert_allclose(tracker.backend.template_feature.numpy(), heads['template_neck'], atol=1e-4)
    for index, frame in enumerate(trace['frames']):
        result = tracker.track(read_rgb(frames / frame['frame']), prior_xywh=frame['state_before'])
        cls_logits, box_ltrb = tracker.head_outputs
        np.testing.assert_allclose(cls_logits, heads['cls_logits'][index], atol=1e-4)
        np.testing.assert_allclose(box_ltrb, heads['box_ltrb'][index][0], atol=1e-4)
        np.testing.assert_allclose(result.box_xywh, frame['state_after'], atol=0.01, err_msg=frame['frame'])
        assert 0.0 <= result.score <= 1.0


def test_free_running_reproduces_every_box(reference_dir, tracker) -> None:
    trace = json.loads((reference_dir / 'free_running_otb_crossing' / 'tracker_trace.json').read_text())
    frames = require(SEQUENCES / trace['sequence'] / 'img', f"sequence {trace['sequence']}")
    tracker.init(read_rgb(frames / '000001.jpg'), trace['init_bbox_xywh'])
    for frame in trace['frames']:
        result = tracker.track(read_rgb(frames / frame['frame']))
        np.testing.assert_allclose(result.box_xywh, frame['state_after'], atol=0.5, err_msg=frame['frame'])


def test_track_sequence_tool_writes_official_boxes(reference_dir, reference_checkpoint, tmp_path) -> None:
    import subprocess

    from conftest import EXECUTABLES
    trace = json.loads((reference_dir / 'free_running_otb_crossing' / 'tracker_trace.json').read_text())
    seq = require(SEQUENCES / trace['sequence'], 'sequence otb_crossing')
    frames = tmp_path / 'frames'
    frames.mkdir()
    for index in range(1, len(trace['frames']) + 2):  # the traced frames only: keep the test short
        (frames / f'{index:06d}.jpg').symlink_to(seq / 'img' / f'{index:06d}.jpg')
    out = tmp_path / 'results.txt'
    subprocess.run([str(EXECUTABLES / 'track_sequence'), str(frames), '--weights', str(reference_checkpoint),
                    '--box', *map(str, trace['init_bbox_xywh']), '--output', str(out)], check=True)
    rows = [list(map(float, line.split(','))) for line in out.read_text().splitlines()]
    assert len(rows) == len(trace['frames']) + 1
    np.testing.assert_allclose(rows[1:], [f['state_after'] for f in trace['frames']], atol=0.5)
