"""The closed loop on the digital PTZ camera over a shared sequence, over DDS, and its metrics.

The loop runs through `run_sequence_loop`, the runner that `scripts/ptz_closed_loop.py` uses (it starts
its nodes itself), so that is what is tested; ptz_sim_node alone on a recording: test_ptz_sim_node.py.
"""
import math

import numpy as np
import pytest

from conftest import require, SEQUENCES
from siamtpn_ros.ptz.closed_loop import Recording
from siamtpn_ros.ptz.ptz_scene import CameraModel
from siamtpn_ros.ptz.sequence_loop import run_sequence_loop, sequence_metrics, sim_parameters
from siamtpn_ros.ptz.video_sources import open_source
from siamtpn_ros.ptz.video_world import VideoWorld


def test_closed_loop_on_a_shared_sequence_keeps_the_target_in_the_window(ros_env, tmp_path) -> None:
    """The controller fed the ground truth follows the wakeboarder (fast, small) over DDS."""
    folder = require(SEQUENCES / 'uav_wakeboard7', 'the shared UAV sequence uav_wakeboard7')
    world = VideoWorld(open_source(str(folder)), CameraModel(640, 360, 60.0))
    run = run_sequence_loop(sim_parameters(str(folder), 10.0), len(world), ros_env, str(tmp_path), 'oracle',
                            progress=False)
    metrics = sequence_metrics(run, world.geometry)
    assert metrics['frames'] == len(world)
    assert metrics['inside'] >= 0.95, metrics
    assert metrics['p95_centring'] < 0.2, metrics
    assert metrics['zoom_max'] > 1.2, metrics   # a small target: it zoomed in
    pans = [j[1] for j in run.joints]
    assert np.ptp(pans) > 0.1   # the head had to turn to follow


def test_sequence_metrics_count_frames_inside_centring_and_zoom() -> None:
    run = Recording(640, 360)
    run.truth = [(0.0, 320.0, 180.0, 64.0, 36.0, True), (0.1, 384.0, 180.0, 128.0, 72.0, True),
                 (0.2, 0.0, 0.0, 0.0, 0.0, False), (0.3, 320.0, 216.0, 64.0, 36.0, True)]
    run.joints = [(t, 0.0, 0.0, zoom, 0.0, 0.0, 0.0) for t, zoom in ((0.0, 1.0), (0.1, 2.0), (0.2, 3.0))]
    metrics = sequence_metrics(run)
    assert metrics['frames'] == 4 and metrics['inside'] == 0.75
    assert metrics['rms_centring'] == pytest.approx(math.sqrt((0.1 ** 2 + 0.1 ** 2) / 3))
    assert (metrics['zoom_mean'], metrics['zoom_min'], metrics['zoom_max']) == (2.0, 1.0, 3.0)
    assert metrics['size_fraction'] == pytest.approx((0.1 + 0.2 + 0.1) / 3)
    assert 'at_edge' not in metrics
