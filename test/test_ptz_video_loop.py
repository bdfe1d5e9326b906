"""The closed loop on the digital PTZ camera over a shared sequence, over DDS, and its metrics.

The loop runs through `run_sequence_loop`, the runner that `scripts/ptz_closed_loop.py` uses (it starts
its nodes itself), so that is what is tested; ptz_sim_node alone on a recording: test_ptz_sim_node.py.
"""
import math

import numpy as np
import pytest

from conftest import require, SEQUENCES
from ros_harness import Client, start_node, stop_node
from siamtpn_ros.ptz.closed_loop import (CAMERA_INFO_TOPIC, centring_errors, COMMAND_TOPIC, ORACLE_TOPIC,
                                         Recorder, Recording, served_in_time, wait_for_wiring,
                                         wait_until_alone)
from siamtpn_ros.ptz.ptz_scene import CameraModel
from siamtpn_ros.ptz.sequence_loop import run_sequence_loop, sequence_metrics, sim_parameters
from siamtpn_ros.ptz.video_sources import open_source
from siamtpn_ros.ptz.video_world import VideoWorld

FPS = 10.0


def test_a_loop_does_not_start_beside_a_simulator_already_running_on_its_domain(ros_env, tmp_path) -> None:
    """A leftover ptz_sim_node would answer play and mix its ground truth into the recording."""
    leftover = start_node('ptz_sim_node', ros_env, {'rate_hz': 2.0}, log_path=str(tmp_path / 'sim.log'))
    client = Client('leftover_watch')
    try:
        assert client.spin_until(lambda: client.node.count_publishers('/groundtruth') > 0, 60), \
            open(leftover.log_path).read()
        with pytest.raises(RuntimeError, match='ptz_sim_node already running on ROS_DOMAIN_ID'):
            wait_until_alone(timeout_s=2.0)
    finally:
        client.close()
        stop_node(leftover)
    assert leftover.returncode == 0
    wait_until_alone(timeout_s=30.0)   # gone: the next loop may start


def test_a_loop_is_played_only_once_the_controller_hears_the_detections(ros_env, tmp_path) -> None:
    """Detections sent before the controller's subscription matched are lost: the head would stand still."""
    wait_until_alone(timeout_s=30.0)
    sim = start_node('ptz_sim_node', ros_env, {'rate_hz': 5.0, 'wait_for_command': True},
                     remaps=[f'cmd:={COMMAND_TOPIC}'], log_path=str(tmp_path / 'sim.log'))
    recorder = Recorder(Recording(640, 360), relay=True)
    controller = None
    try:
        assert recorder.spin_until(lambda: recorder.recording.truth, 60), open(sim.log_path).read()
        expected = f'missing: ptz_controller_node subscribed to {ORACLE_TOPIC}'
        with pytest.raises(RuntimeError, match=expected) as failure:
            wait_for_wiring(recorder, [sim], ORACLE_TOPIC, timeout_s=2.0)
        assert 'ptz_sim_node' not in str(failure.value)   # the simulator's side is wired
        remaps = [f'detection:={ORACLE_TOPIC}', f'camera_info:={CAMERA_INFO_TOPIC}']
        controller = start_node('ptz_controller_node', ros_env, {}, remaps=remaps,
                                log_path=str(tmp_path / 'controller.log'))
        wait_for_wiring(recorder, [sim, controller], ORACLE_TOPIC, timeout_s=60.0)
        assert recorder.oracle.get_subscription_count() >= 2
    finally:
        recorder.close()
        for process in (controller, sim):
            if process is not None:
                stop_node(process)


def test_closed_loop_on_a_shared_sequence_keeps_the_target_in_the_window(ros_env, tmp_path) -> None:
    """The controller fed the ground truth follows the wakeboarder (fast, small) over DDS.

    The centring band is judged on the frames the loop was served in time (idle: all of them, p95
    ~0.09): with another CPU-heavy job beside it a starved controller or relay left the target
    uncorrected for a moment (p95 0.30 over all frames), which says nothing of the control law.
    """
    folder = require(SEQUENCES / 'uav_wakeboard7', 'the shared UAV sequence uav_wakeboard7')
    world = VideoWorld(open_source(str(folder)), CameraModel(640, 360, 60.0))
    run = run_sequence_loop(sim_parameters(str(folder), FPS), len(world), ros_env, str(tmp_path), 'oracle',
                            progress=False)
    metrics = sequence_metrics(run, world.geometry)
    assert metrics['frames'] == len(world)
    assert metrics['inside'] >= 0.95, metrics
    errors = centring_errors(run)
    served = errors[served_in_time(run, errors[:, 0], late_s=3 / FPS)]
    assert len(served) >= len(world) // 2, f'{len(served)} of {len(world)} frames served in time'
    p95 = float(np.percentile(np.max(np.abs(served[:, 1:]), axis=1), 95))
    assert p95 < 0.2, (p95, len(served), metrics)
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


def test_frames_near_a_stall_of_the_loop_are_not_judged() -> None:
    run = Recording(640, 360)
    run.truth = [(100.0 + 0.1 * i, 320.0, 180.0, 10.0, 10.0, True) for i in range(50)]
    ticks = [100.0 + 0.05 * i for i in range(20)] + [101.5 + 0.05 * i for i in range(60)]  # 0.95 -> 1.5 s
    run.commands = [(t, 0.0, 0.0, 0.0) for t in ticks]
    run.relays = [(100.0 + 0.1 * i, 100.01 + 0.1 * i) for i in range(50)]
    run.relays[35] = (103.5, 103.85)  # relayed 0.35 s late
    times = np.arange(50) * 0.1
    served = served_in_time(run, times, late_s=0.3)
    left_out = times[~served]
    assert left_out.min() == pytest.approx(0.8) and left_out.max() == pytest.approx(4.8)
    assert not served[(times > 0.75) & (times < 2.5)].any()   # the commands' gap, 0.2 s before to 1 s after
    assert not served[(times > 3.3) & (times < 4.85)].any()   # the late relay
    assert served[(times > 2.55) & (times < 3.25)].all() and served[times < 0.75].all()


def test_a_late_frame_of_the_simulator_is_a_stall_too() -> None:
    run = Recording(640, 360)
    stamps = [100.0 + 0.1 * i for i in range(10)] + [101.5 + 0.1 * i for i in range(10)]  # 0.9 -> 1.5 s
    run.truth = [(t, 320.0, 180.0, 10.0, 10.0, True) for t in stamps]
    run.commands = [(100.0 + 0.05 * i, 0.0, 0.0, 0.0) for i in range(60)]
    times = np.asarray(stamps) - 100.0
    served = served_in_time(run, times, late_s=0.3)
    assert served[times < 0.65].all() and not served[times > 0.75].any()
