"""The operator's pick waits for the target to come wholly into view: ptz_sim_node's real stream, over DDS.

The demo crashed (`TypeError: 'NoneType' object is not iterable`) when its nodes came up after the
simulated target had left the view: it picked the latest ground truth, which had no box.
"""
import time

import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from vision_msgs.msg import Detection2D

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from ros_harness import Client
from siamtpn_ros.ptz.operator_pick import visible_box, wait_for_target

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
# Seed 0 with the head 32 degrees off: the target comes into the (still) camera's view at frame 177
# (11.8 s of simulated time at 15 Hz) and stays for more than 2 s.
SIM = {'seed': 0, 'start_offset_deg': 32.0, 'rate_hz': 15.0, 'width': 640, 'height': 360}


@launch_pytest.fixture(scope='module')
def sim_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    return launch_helpers.isolated(ros_env, launch_helpers.LaunchedNode('ptz_sim_node', SIM))


@pytest.mark.launch(fixture=sim_launch)
def test_the_pick_waits_until_the_target_is_in_view_and_not_cut_by_the_border(sim_launch) -> None:
    client = Client('operator_pick_test')
    truth = []
    client.node.create_subscription(Detection2D, '/groundtruth', truth.append, RELIABLE)
    reports = []
    try:
        assert client.spin_until(lambda: truth, 60), sim_launch[1].output()
        assert visible_box(truth[-1]) is None and truth[-1].bbox.size_x == 0  # out of view: no box at all

        # Bounded: still out of view, it gives up after the timeout and says it waited.
        started = time.monotonic()
        assert wait_for_target(client, lambda: truth[-1], 2.0, reports.append, every_s=0.5) is None
        assert time.monotonic() - started >= 2.0
        assert all(visible_box(t) is None for t in truth), 'the target came into view early: move it off'
        assert reports and all('waiting for the target to come into view' in r for r in reports)

        size = (SIM['width'], SIM['height'])
        box = wait_for_target(client, lambda: truth[-1], 60.0, reports.append, every_s=5.0, frame_size=size)
        assert box is not None, sim_launch[1].output()
        assert box == visible_box(truth[-1], size) and box[2] > 0 and box[3] > 0
        assert sum(visible_box(t) is None for t in truth) > 30  # the first boxes were absent
        # It came in across the border: half in view, it was not picked until the border no longer cut it.
        cut = [t for t in truth if visible_box(t) is not None and visible_box(t, size) is None]
        assert cut, 'the target was never cut by the border: nothing tested'
        x, y, w, h = box
        assert x >= 2 and y >= 2 and x + w <= size[0] - 2 and y + h <= size[1] - 2
    finally:
        client.close()
