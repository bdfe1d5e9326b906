"""The README's demo on a real recording (`--sequence`), shortened: the same loop and outputs."""
import json
import subprocess
import sys

import pytest

from conftest import require, ROOT, SEQUENCES
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_ros.bags.bag_io import read_messages


def test_demo_on_a_shared_sequence_tracks_steers_and_leaves_its_outputs(ros_env, tmp_path) -> None:
    folder = require(SEQUENCES / 'uav_wakeboard7', 'the shared UAV sequence uav_wakeboard7')
    if not DEFAULT_MODEL.is_file():
        pytest.skip(f'the default model {DEFAULT_MODEL} is not in this checkout')
    result = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'demo.py'), '--sequence', str(folder),
                             '--duration', '3', '--output', str(tmp_path)],
                            env=ros_env, capture_output=True, text=True, timeout=400)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert 'a window into' in result.stdout and '(30 frames)' in result.stdout
    summary = json.loads((tmp_path / 'summary.json').read_text())
    assert summary['frames_tracked'] >= 30 and summary['mean_iou'] > 0.3
    assert (tmp_path / 'run.png').stat().st_size > 10_000
    commands = [m for _, _, m, _ in read_messages(str(tmp_path / 'run_bag'), ['/ptz_controller_node/cmd'])]
    assert any(abs(v) > 0 for m in commands for v in m.velocity)   # the loop steered the window


def test_demo_refuses_a_missing_recording_naming_it(ros_env, tmp_path) -> None:
    missing = tmp_path / 'no_such_sequence'
    result = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'demo.py'), '--sequence', str(missing)],
                            env=ros_env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and f'{missing}: no such sequence folder or bag' in result.stderr
