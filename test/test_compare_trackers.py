"""compare_trackers: every tracker through the same OPE harness; unavailable peers are named, not fatal."""
import json

import pytest

from conftest import SHARED
from siamtpn_core.cli.compare_trackers import main
from siamtpn_core.evaluation.trackers import first_boxes, start_box, STARTS
from siamtpn_core.synthetic import ProceduralSequence


def test_side_by_side_table_on_a_generated_sequence(tmp_path, project_checkpoint) -> None:
    ProceduralSequence(8, length=10, size=(240, 320)).write(tmp_path / 'seq')
    code = main(['--sequences', str(tmp_path), '--weights', str(project_checkpoint), '--trackers',
                 'siamtpn,mil,csrt,nanotrack', '--nanotrack-dir', str(SHARED / 'peers' / 'nanotrack_v2'),
                 '--output', str(tmp_path / 'out')])
    assert code == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    ran = {row['tracker'] for row in summary['overall']}
    assert {'SiamTPN', 'MIL'} <= ran
    assert set(summary['skipped']) <= {'csrt', 'nanotrack'}  # only the optional peers may be missing
    assert all(summary['skipped'].values())                   # ... and each says why
    assert len(ran) + len(summary['skipped']) == 4
    assert all(0.0 <= row['auc'] <= 1.0 and row['fps'] > 0 for row in summary['overall'])
    assert (tmp_path / 'out' / 'seq_curves.png').stat().st_size > 1000
    assert 'SiamTPN' in (tmp_path / 'out' / 'table.md').read_text()


def test_one_row_per_checkpoint_and_a_missing_one_is_named(tmp_path, project_checkpoint) -> None:
    from siamtpn_core.checkpoint import save_random_checkpoint
    other = tmp_path / 'other.pt'
    save_random_checkpoint(str(other), seed=5)
    ProceduralSequence(9, length=8, size=(240, 320)).write(tmp_path / 'seq')
    code = main(['--sequences', str(tmp_path / 'seq'), '--trackers', 'siamtpn',
                 '--weights', f'first={project_checkpoint}', str(other), f'gone={tmp_path / "absent.pt"}',
                 '--output', str(tmp_path / 'out')])
    assert code == 0
    summary = json.loads((tmp_path / 'out' / 'summary.json').read_text())
    assert {row['tracker'] for row in summary['overall']} == {'SiamTPN (first)', 'SiamTPN (other)'}
    rows = {row['tracker']: row for row in summary['per_sequence']}
    assert rows['SiamTPN (first)']['auc'] != rows['SiamTPN (other)']['auc']  # two networks really ran
    assert 'absent.pt' in summary['skipped']['siamtpn:gone']


def test_the_first_start_is_the_true_box_and_the_others_are_perturbed_around_it() -> None:
    truth = (100.0, 50.0, 40.0, 20.0)
    assert first_boxes(truth, 1) == [truth]
    boxes = first_boxes(truth, len(STARTS))
    assert boxes[0] == truth and len(boxes) == len(STARTS)
    assert boxes[1:] == [start_box(truth, *start) for start in STARTS[1:]]
    assert all(box != truth for box in boxes[1:])


def test_robust_settings_reach_the_robust_trackers_only_and_a_wrong_one_is_refused(capsys) -> None:
    from siamtpn_core.cli.compare_trackers import tracker_factories
    from siamtpn_core.robust import RobustConfig
    robust = RobustConfig.with_settings(['own_slack=none', 'redetect=false'])
    factories = tracker_factories(['siamtpn'], [('default', 'model.pt')], '', ('official', 'robust'),
                                  robust=robust, backend='torch')
    assert factories['siamtpn:robust'].keywords['robust'] == robust
    assert 'robust' not in factories['siamtpn'].keywords
    with pytest.raises(SystemExit) as refused:
        main(['--sequences', '.', '--robust', 'own_slack=much'])
    assert refused.value.code == 2
    assert 'own_slack takes float values' in capsys.readouterr().err
    with pytest.raises(ValueError, match='candidates takes int values'):
        RobustConfig.with_settings(['candidates=none'])  # only an optional setting can be switched off
