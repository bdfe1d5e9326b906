"""The README's demo, shortened: simulator, tracker and controller over DDS; outputs agree with the bag."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_ros.bags.bag_io import detection_box, read_messages, stamp_ns
from siamtpn_ros.common.messages import timing_values

MODEL = DEFAULT_MODEL


# Not launch_pytest: scripts/demo.py starts its nodes itself, run as a user runs it, and that is under test.
@pytest.fixture(scope='module')
def demo(tmp_path_factory, ros_env):
    if not MODEL.is_file():
        pytest.skip(f'the default model {MODEL} is not in this checkout')
    out = tmp_path_factory.mktemp('demo')
    result = subprocess.run([sys.executable, str(ROOT / 'scripts' / 'demo.py'), '--duration', '6', '--output',
                             str(out)], env=ros_env, capture_output=True, text=True, timeout=400)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return out, result.stdout


def test_demo_leaves_video_plot_summary_and_bag(demo) -> None:
    out, stdout = demo
    for stage in ('1/5', '2/5', '3/5', '4/5', '5/5'):
        assert f'[demo {stage}]' in stdout
    assert (out / 'tracking.mp4').stat().st_size > 10_000 or (out / 'tracking.gif').stat().st_size > 10_000
    assert (out / 'run.png').stat().st_size > 10_000
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['frames_tracked'] >= 6 * 15 and summary['tracker_fps'] > 0


def test_summary_agrees_with_the_recorded_bag(demo) -> None:
    out, _ = demo
    summary = json.loads((out / 'summary.json').read_text())
    images, truth, detections, states = [], {}, {}, {}
    topics = ['/camera/image_raw', '/groundtruth', '/tracker_node/detection', '/tracker_node/timing']
    for topic, _, msg, _ in read_messages(str(out / 'run_bag'), topics):
        if topic == '/camera/image_raw':
            images.append(stamp_ns(msg))
        elif topic == '/groundtruth':
            truth[stamp_ns(msg)] = detection_box(msg) if len(msg.results) else None
        elif topic == '/tracker_node/detection':
            detections[stamp_ns(msg)] = detection_box(msg)
        else:
            states[stamp_ns(msg)] = timing_values(msg)
    assert summary['frames'] == len(images)
    first = min(s for s, v in states.items() if v['state'] != 'IDLE')
    tracked = [s for s in images if s >= first]
    assert summary['frames_tracked'] == len(tracked)
    assert summary['frames_lost'] == sum(1 for s in tracked if states.get(s, {}).get('state') == 'LOST')
    ious, off = [], 0
    for stamp in tracked:
        if truth.get(stamp) is None:
            off += states.get(stamp, {}).get('state') == 'TRACKING' and stamp in detections
            continue
        gx, gy, gw, gh = truth[stamp]
        if stamp not in detections:
            ious.append(0.0)
            continue
        x, y, w, h = detections[stamp]
        iw = max(0.0, min(x + w, gx + gw) - max(x, gx))
        ih = max(0.0, min(y + h, gy + gh) - max(y, gy))
        ious.append(iw * ih / (w * h + gw * gh - iw * ih))
        off += states.get(stamp, {}).get('state') == 'TRACKING' and ious[-1] < 0.1
    assert summary['mean_iou'] == pytest.approx(float(np.mean(ious)), abs=1e-9)
    assert summary['frames_tracking_off_target'] == off
    assert summary['switches'] <= off
    centres = np.array([((b[0] + b[2] / 2 - 320) / 640, (b[1] + b[3] / 2 - 180) / 360)
                        for s in tracked if (b := truth.get(s)) is not None])
    assert summary['rms_centring_error'] == pytest.approx(math.sqrt(np.mean(np.sum(centres ** 2, axis=1))))
    steps = [float(states[s]['total_ms']) for s in tracked if s in states]
    assert summary['tracker_fps'] == pytest.approx(1000 / np.median(steps))


def test_demo_replays_a_users_bag_with_ope_metrics(tmp_path, ros_env) -> None:
    if not MODEL.is_file():
        pytest.skip(f'the default model {MODEL} is not in this checkout')
    from conftest import EXECUTABLES
    from siamtpn_core.synthetic import ProceduralSequence
    ProceduralSequence(5, length=12, size=(240, 320)).write(tmp_path / 'seq')
    made = subprocess.run([str(EXECUTABLES / 'seq2bag'), str(tmp_path / 'seq'), str(tmp_path / 'bag')],
                          capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    out = tmp_path / 'out'
    command = [sys.executable, str(ROOT / 'scripts' / 'demo.py'), '--bag', str(tmp_path / 'bag'),
               '--output', str(out)]
    result = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    summary = json.loads((out / 'summary.json').read_text())
    assert summary['frames'] == 12 and summary['frames_processed'] == 11
    assert 0.0 <= summary['ope_auc'] <= 1.0 and (out / 'ope' / 'run' / 'curves.png').is_file()
    assert (out / 'run.png').is_file()
    assert (out / 'tracking.mp4').is_file() or (out / 'tracking.gif').is_file()


def _last_line(text: str) -> str:
    return text.strip().splitlines()[-1] if text.strip() else ''


def test_demo_says_why_when_the_target_never_comes_into_view(tmp_path, ros_env) -> None:
    """The camera looks away from the target (180 degrees off): no traceback, one sentence, exit 1."""
    if not MODEL.is_file():
        pytest.skip(f'the default model {MODEL} is not in this checkout')
    command = [sys.executable, str(ROOT / 'scripts' / 'demo.py'), '--start-offset-deg', '180',
               '--pick-timeout', '4', '--duration', '2', '--output', str(tmp_path / 'out')]
    result = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 1, result.stdout[-3000:] + result.stderr[-3000:]
    assert 'Traceback' not in result.stdout + result.stderr, result.stderr[-3000:]
    assert 'waiting for the target to come into view' in result.stdout
    assert _last_line(result.stderr) == ('demo: the target did not come into view of the camera within 4 s, '
                                         'so there was nothing to pick'), result.stderr[-3000:]


def test_demo_says_why_when_a_bag_has_no_box_to_pick(tmp_path, ros_env) -> None:
    from conftest import EXECUTABLES
    from siamtpn_core.synthetic import ProceduralSequence
    sequence = ProceduralSequence(5, length=4, size=(240, 320)).write(tmp_path / 'seq')
    (sequence / 'groundtruth.txt').write_text('NaN,NaN,NaN,NaN\n' * 4)
    made = subprocess.run([str(EXECUTABLES / 'seq2bag'), str(sequence), str(tmp_path / 'bag')],
                          capture_output=True, text=True, timeout=120)
    assert made.returncode == 0, made.stderr
    command = [sys.executable, str(ROOT / 'scripts' / 'demo.py'), '--bag', str(tmp_path / 'bag'), '--output',
               str(tmp_path / 'out')]
    result = subprocess.run(command, env=ros_env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 1 and 'Traceback' not in result.stderr, result.stderr[-3000:]
    assert _last_line(result.stderr) == (f'demo: {tmp_path / "bag"} has no /groundtruth box to set the '
                                         'target from: give --box X Y W H')
