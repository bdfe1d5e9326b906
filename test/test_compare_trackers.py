"""compare_trackers: every tracker through the same OPE harness; unavailable peers are named, not fatal."""
import json

import cv2

from conftest import SHARED
from siamtpn_core.cli.compare_trackers import main
from siamtpn_core.synthetic import ProceduralSequence


def test_side_by_side_table_on_a_generated_sequence(tmp_path, project_checkpoint) -> None:
    sequence = ProceduralSequence(8, length=10, size=(240, 320))
    folder = tmp_path / 'seq'
    (folder / 'img').mkdir(parents=True)
    lines = []
    for index in range(10):
        frame = sequence.frame(index)
        bgr = cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR)
        cv2.imwrite(str(folder / 'img' / f'{index + 1:04d}.png'), bgr)
        lines.append(','.join(f'{v:.1f}' for v in frame.box_xywh) if frame.visible else 'nan,nan,nan,nan')
    (folder / 'groundtruth.txt').write_text('\n'.join(lines) + '\n')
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
