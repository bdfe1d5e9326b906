"""seq2bag -> bag_replay -> evaluate through a tracker_node launched by launch_pytest: the core's boxes."""
import json
import pathlib

import cv2
import pytest

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from launch_helpers import LaunchedNode
from ros_harness import bag_test_sequence, run_tool
from siamtpn_core import Tracker
from siamtpn_ros.bags.bag_io import detection_box, read_messages, stamp_ns, topics
from tracker_harness import tracker_parameters


@launch_pytest.fixture
def camera_tracker(ros_env: dict, project_checkpoint: pathlib.Path) -> launch_helpers.LaunchFixture:
    node = LaunchedNode('tracker_node', tracker_parameters(project_checkpoint),
                        remaps=[('image', '/camera/image_raw')])
    return launch_helpers.isolated(ros_env, node)


@pytest.mark.launch(fixture=camera_tracker)
@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_round_trip_through_tracker_node_matches_core(camera_tracker, tmp_path, ros_env, project_checkpoint,
                                                      storage):
    sequence = bag_test_sequence(tmp_path / 'seq')
    made = run_tool('seq2bag', sequence, tmp_path / 'in', '--storage', storage, '--fps', 10)
    assert made.returncode == 0, made.stderr
    assert topics(str(tmp_path / 'in'))['/camera/image_raw'] == ('sensor_msgs/msg/Image', 12)
    # bag_replay is a command-line tool: it runs to its end as a user runs it (launch adds nothing there)
    replay = run_tool('bag_replay', tmp_path / 'in', tmp_path / 'out', '--storage', storage, env=ros_env)
    yield
    node_output = camera_tracker[1].assert_stopped_on_sigint()
    assert replay.returncode == 0, replay.stderr + node_output
    assert 'replayed 12 frames: 11 answered, 0 timed out' in replay.stdout

    frames, truth = [], []
    for _, _, msg, _ in read_messages(str(tmp_path / 'in'), ['/camera/image_raw', '/groundtruth']):
        if msg.__msgtype__.endswith('Image'):
            frames.append(cv2.cvtColor(msg.data.reshape(msg.height, msg.width, 3), cv2.COLOR_BGR2RGB))
        else:
            truth.append(detection_box(msg))
    out = read_messages(str(tmp_path / 'out'), ['/tracker_node/detection'])
    detections = [(stamp_ns(m), m) for _, _, m, _ in out]
    assert len(detections) == 11
    core = Tracker.from_checkpoint(str(project_checkpoint), score_threshold=0.0)
    core.init(frames[0], truth[0])
    for frame, (_, detection) in zip(frames[1:], sorted(detections, key=lambda d: d[0])):
        x, y, w, h = core.track(frame).box_xywh
        b = detection.bbox
        assert (b.center.position.x, b.center.position.y, b.size_x, b.size_y) == (x + w / 2, y + h / 2, w, h)

    evaluated = run_tool('evaluate', '--bag', tmp_path / 'out', '--output', tmp_path / 'eval')
    assert evaluated.returncode == 0, evaluated.stderr
    summary = json.loads((tmp_path / 'eval' / 'summary.json').read_text())[0]
    assert summary['frames'] == sum(t is not None for t in truth)
    assert (tmp_path / 'eval' / 'out' / 'curves.png').stat().st_size > 1000
    assert 0.0 <= summary['auc'] <= 1.0 and summary['fps'] > 0
