"""tracker_node ends within 5 s of SIGTERM or SIGINT, exit code 0, in whatever state it is in; the others too.

5 s is the contract (../shared/docs/INTERFACE.md; docker waits 10 s before SIGKILL). rclpy's own
handling let a SIGTERM be lost about half the time after a run of tracked frames (see
siamtpn_ros.common.node_runner); the failure was intermittent, so every state is tried several times.
Each case reports the exit time it measured (`exit_s` in the JUnit properties, and on stdout with -s).
"""
import os
import signal
import subprocess
import sys
import tempfile
import time

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from ros_harness import Client, moving_square_sequence, start_node
from siamtpn_ros.common.node_runner import WATCHDOG_S
from tracker_harness import encode, TrackerUnderTest

EXIT_WITHIN_S = 5.0
REPEATS = 3
FRAMES, BOXES = moving_square_sequence(31, height=360, width=640)


def _tracking(node: TrackerUnderTest) -> None:
    node.publish(encode(FRAMES[0], 'bgr8'))
    assert node.set_target(list(BOXES[0]))[0]
    for frame in FRAMES[1:]:
        node.publish(encode(frame, 'bgr8'))
    node.client.spin_for(0.5)  # then idle, as in the sessions that hung


def _idle(node: TrackerUnderTest) -> None:
    node.client.spin_for(0.2)


def _dropping_stale(node: TrackerUnderTest) -> None:
    _tracking_briefly(node)
    for frame in FRAMES[3:10]:
        msg = encode(frame, 'bgr8')
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(time.time_ns() - 2_000_000_000, 10 ** 9)
        node.image_pub.publish(msg)
        node.client.spin_for(0.05)


def _after_malformed(node: TrackerUnderTest) -> None:
    _tracking_briefly(node)
    bad = encode(FRAMES[3], 'bgr8')
    bad.data = bytes(bad.data)[:500]
    for _ in range(10):
        node.publish(bad, wait_timing=False)


def _request_pending(node: TrackerUnderTest) -> None:
    node.publish(encode(FRAMES[0], 'bgr8'))
    client = node.client.node.create_client(SetParameters, '/tracker_node/set_parameters')
    assert client.wait_for_service(timeout_sec=10)
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=list(BOXES[0]))
    client.call_async(SetParameters.Request(parameters=[Parameter(name='target_box', value=value)]))
    node.client.spin_for(0.001)  # sent; the answer is not awaited


def _mid_frame(node: TrackerUnderTest) -> None:
    _tracking_briefly(node)
    node.image_pub.publish(encode(FRAMES[5], 'bgr8'))
    time.sleep(0.02)  # the network takes ~70 ms on this frame size


def _tracking_briefly(node: TrackerUnderTest) -> None:
    node.publish(encode(FRAMES[0], 'bgr8'))
    assert node.set_target(list(BOXES[0]))[0]
    for frame in FRAMES[1:3]:
        node.publish(encode(frame, 'bgr8'))


STATES = {'idle': _idle, 'tracking': _tracking, 'dropping_stale': _dropping_stale,
          'after_malformed': _after_malformed, 'request_pending': _request_pending, 'mid_frame': _mid_frame}


# SIGTERM in every state; SIGINT (Ctrl-C) where SIGTERM used to hang, and mid-frame.
CASES = [(signal.SIGTERM, state) for state in sorted(STATES)] + \
    [(signal.SIGINT, 'tracking'), (signal.SIGINT, 'mid_frame')]


# Harness, not launch: each case signals the node's pid at a chosen moment and times the exit to the ms.
@pytest.mark.parametrize('repeat', range(REPEATS))
@pytest.mark.parametrize('signum, state', CASES, ids=[f'{s.name}-{state}' for s, state in CASES])
def test_node_exits_promptly_with_code_zero(ros_env, project_checkpoint, record_property, signum, state,
                                            repeat):
    # 1 s, not the default 0.5: a fresh frame late by more than that on a loaded machine is dropped as stale
    # without a timing, which the harness waits for; the stale case's frames are 2 s old.
    node = TrackerUnderTest(ros_env, project_checkpoint, max_frame_age_ms=1000.0)
    try:
        STATES[state](node)
        assert node.process.poll() is None
        sent = time.monotonic()
        node.process.send_signal(signum)
        try:
            code = node.process.wait(timeout=10)
        except Exception:
            node.process.kill()
            raise AssertionError(f'tracker_node still running 10 s after {signum.name} in state {state}')
        elapsed = time.monotonic() - sent
    finally:
        output = node.close()
    record_property('exit_s', round(elapsed, 3))
    print(f'tracker_node exited {elapsed:.3f} s after {signum.name} in state {state}')
    assert code == 0, output[-2000:]
    assert elapsed < EXIT_WITHIN_S, f'{elapsed:.2f} s to exit after {signum.name} in state {state}'


# The other nodes share the same runner (siamtpn_ros.common.node_runner): one case each, while running.
@pytest.mark.parametrize('signum', [signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
@pytest.mark.parametrize('name, topic', [('ptz_sim_node', '/camera/image_raw'),
                                         ('ptz_controller_node', '/ptz_controller_node/cmd_twist')])
def test_the_other_nodes_exit_promptly_with_code_zero(ros_env, record_property, name, topic, signum):
    log = tempfile.NamedTemporaryFile(prefix=f'{name}_', suffix='.log', delete=False)
    log.close()
    process = start_node(name, ros_env, {'width': 320, 'height': 180} if name == 'ptz_sim_node' else {},
                         log_path=log.name)
    client = Client('shutdown_test_client')
    try:
        # Up and spinning: its publisher is there (the simulator also renders a frame per tick).
        assert client.spin_until(lambda: client.node.count_publishers(topic) > 0, 60), open(log.name).read()
        sent = time.monotonic()
        process.send_signal(signum)
        code = process.wait(timeout=10)
        elapsed = time.monotonic() - sent
    finally:
        client.close()
        if process.poll() is None:
            process.kill()
        output = open(log.name).read()
        os.unlink(log.name)
    record_property('exit_s', round(elapsed, 3))
    print(f'{name} exited {elapsed:.3f} s after {signum.name}')
    assert code == 0, output[-2000:]
    assert elapsed < EXIT_WITHIN_S, f'{elapsed:.2f} s to exit after {signum.name}'


def test_a_teardown_that_hangs_holding_the_gil_still_ends_the_process_with_its_stack(ros_env):
    """The runner's last resort, outside Python: faulthandler prints every thread's stack, a POSIX timer's
    thread ends the process with code 0 (as a node stopped on request does, whatever held it up)."""
    helper = os.path.join(os.path.dirname(__file__), 'helpers', 'stuck_teardown_node.py')
    process = subprocess.Popen([sys.executable, helper], env=ros_env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        assert 'up' in process.stdout.readline()
        sent = time.monotonic()
        process.send_signal(signal.SIGINT)
        code = process.wait(timeout=WATCHDOG_S + 10)
        elapsed = time.monotonic() - sent
    finally:
        if process.poll() is None:
            process.kill()
    output = process.stdout.read()
    assert code == 0, output
    assert WATCHDOG_S - 0.5 < elapsed < WATCHDOG_S + 3.0, elapsed
    assert 'in destroy_node' in output and 'stuck_teardown_node.py' in output, output
