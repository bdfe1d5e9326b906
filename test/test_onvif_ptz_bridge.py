"""onvif_ptz_bridge launched for the module, talking SOAP to loopback ONVIF devices (onvif_device).

One bridge drives a device with the right password (from an environment variable), one has the wrong
password, one drives a device whose replies are out of range or malformed, one has no camera at all.
"""
import asyncio
import math
import os
import signal
import socket
import time
from typing import Dict, Iterator, List

import pytest

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest

onvif_device = pytest.importorskip('onvif_device', reason='onvif-zeep-async is not installed')
from ros_harness import HeadCommander  # noqa: E402

NAMES = ['camera', 'camera_wrong_password', 'camera_bad_replies', 'camera_unreachable']
CMD = '/onvif_test/cmd'
USER, PASSWORD, WRONG_PASSWORD = 'operator', 's3cret-Pa55', 'guessed-Pa55'
PASSWORD_ENV = 'SIAMTPN_TEST_ONVIF_PASSWORD'
TIMEOUT_S = 0.5


def _closed_port() -> int:
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


@pytest.fixture(scope='module')
def devices() -> Iterator[Dict[str, 'onvif_device.OnvifDevice']]:
    good, bad = onvif_device.OnvifDevice(USER, PASSWORD), onvif_device.OnvifDevice(USER, PASSWORD)
    yield {'camera': good, 'camera_wrong_password': good, 'camera_bad_replies': bad}
    good.close()
    bad.close()


def _bridge(name: str, port: int, **parameters) -> launch_helpers.LaunchedNode:
    values = {'host': '127.0.0.1', 'port': port, 'user': USER, 'password_env': PASSWORD_ENV,
              'timeout_s': TIMEOUT_S, 'retry_s': 0.5, 'status_hz': 5.0, 'zoom_range': [1.0, 10.0],
              'request_timeout_s': 2.0, **parameters}
    return launch_helpers.LaunchedNode('onvif_ptz_bridge', values, name=name,
                                       remaps=[('cmd', CMD), ('joint_states', f'/{name}/joint_states')])


@launch_pytest.fixture(scope='module')
def bridges_launch(ros_env: dict, devices) -> launch_helpers.LaunchFixture:
    os.environ[PASSWORD_ENV] = PASSWORD  # what the launched bridges inherit; never a parameter
    return launch_helpers.isolated(
        ros_env, _bridge('camera', devices['camera'].port),
        _bridge('camera_wrong_password', devices['camera'].port, password=WRONG_PASSWORD),
        _bridge('camera_bad_replies', devices['camera_bad_replies'].port),
        _bridge('camera_unreachable', _closed_port()))


pytestmark = pytest.mark.launch(fixture=bridges_launch)


def _ready(launched: List[launch_helpers.LaunchedNode]) -> HeadCommander:
    controller = HeadCommander('onvif_test_controller', CMD, NAMES)
    subscribed = lambda: controller.publisher.get_subscription_count() >= len(NAMES)  # noqa: E731
    assert controller.client.spin_until(subscribed, 60), '\n'.join(n.output()[-1500:] for n in launched)
    connected = lambda: all('profile profile_ptz' in launched[i].output() for i in (0, 2))  # noqa: E731
    assert controller.client.spin_until(connected, 60), '\n'.join(n.output()[-1500:] for n in launched)
    return controller


@pytest.fixture(scope='module')
def controller(bridges_launch, event_loop: asyncio.AbstractEventLoop) -> Iterator[HeadCommander]:
    controller = launch_helpers.while_launch_runs(event_loop, _ready, list(bridges_launch[1:]))
    yield controller
    controller.client.close()


def _launched(bridges_launch, name: str) -> launch_helpers.LaunchedNode:
    return bridges_launch[1 + NAMES.index(name)]


def _velocities(requests) -> List[tuple]:
    out = []
    for request in requests:
        velocity = request.body.Velocity
        out.append((velocity.PanTilt.x, velocity.PanTilt.y, velocity.Zoom.x if velocity.Zoom else None))
    return out


def test_connects_and_reads_the_configuration_options(controller, devices):
    device = devices['camera']
    options = device.taken('GetConfigurationOptions')
    assert options and options[0].body == onvif_device.CONFIGURATION
    assert not device.problems, device.problems


def test_continuous_move_normalised_into_the_advertised_ranges(controller, devices):
    """Pan +0.3 rad/s (REP 103: left), tilt +0.2 (down), zoom +0.25/s; pan/tilt full rate 1, zoom 0.5."""
    device, since = devices['camera'], time.monotonic()
    controller.command_for(0.8, 0.3, 0.2, 0.25)
    moves = device.taken('ContinuousMove', since)
    assert moves, 'no ContinuousMove'
    # ONVIF: positive x pans right, positive y tilts up; ranges pan [-0.8, 0.8], tilt [-0.5, 0.5], zoom 0.25.
    assert _velocities(moves)[-1] == pytest.approx((-0.3 * 0.8, -0.2 * 0.5, 0.5 * 0.25))
    body = moves[-1].body
    assert body.ProfileToken == onvif_device.PROFILE
    assert body.Velocity.PanTilt.space == onvif_device.PAN_TILT_VELOCITY
    assert body.Timeout.total_seconds() == pytest.approx(1.0)  # camera_timeout_s, inside [1, 30]
    since = time.monotonic()
    controller.command_for(0.8, 5.0, -5.0, 5.0)   # beyond full speed: the ends of the ranges, no further
    assert _velocities(device.taken('ContinuousMove', since))[-1] == pytest.approx((-0.8, 0.5, 0.25))
    assert not device.problems, device.problems
    controller.command_for(0.3, 0.0, 0.0)


def test_silent_controller_stops_the_head_once(controller, devices):
    device = devices['camera']
    controller.command_for(0.8, -0.4, 0.1)
    stopped_at = time.monotonic()
    controller.client.spin_for(TIMEOUT_S + 1.5)
    stops = device.taken('Stop', stopped_at)
    assert len(stops) == 1, [s.at - stopped_at for s in stops]
    assert TIMEOUT_S - 0.1 < stops[0].at - stopped_at < TIMEOUT_S + 1.0
    assert stops[0].body.PanTilt is True and stops[0].body.Zoom is True
    assert not [m for m in device.taken('ContinuousMove', stopped_at) if m.at > stops[0].at]


def test_get_status_is_polled_into_joint_states(controller, devices):
    device, joints = devices['camera'], controller.joints['camera']
    device.position = (0.5, 0.25, 0.5)  # generic spaces: pan 90 deg right, tilt 22.5 deg up, zoom halfway

    def polled() -> bool:  # the bridge's next GetStatus poll after the move
        return bool(joints) and joints[-1].position == pytest.approx([-math.pi / 2, -math.pi / 8, 5.5])
    assert controller.client.spin_until(polled, 10), f'the new position was never polled: {joints[-1:]}'
    assert list(joints[-1].name) == ['pan_joint', 'tilt_joint', 'zoom_joint']
    device.position = (-0.25, -0.5, 0.0)
    assert controller.client.spin_until(lambda: joints[-1].position[0] == pytest.approx(math.pi / 4), 5)
    assert joints[-1].position == pytest.approx([math.pi / 4, math.pi / 4, 1.0])


def test_wrong_password_is_refused_retried_and_no_password_is_ever_logged(controller, bridges_launch):
    node = _launched(bridges_launch, 'camera_wrong_password')
    said = lambda: 'cannot reach ONVIF camera' in node.output()  # noqa: E731
    assert controller.client.spin_until(said, 20), node.output()
    assert 'not authorized' in node.output().lower() and 'retrying every 0.5 s' in node.output()
    assert node.running()
    for launched in bridges_launch[1:]:
        assert PASSWORD not in launched.output() and WRONG_PASSWORD not in launched.output()
    assert 'password set' in _launched(bridges_launch, 'camera').output()


def test_unreachable_camera_is_a_clear_log_line_and_retries(controller, bridges_launch):
    node = _launched(bridges_launch, 'camera_unreachable')
    said = lambda: 'cannot reach ONVIF camera 127.0.0.1:' in node.output()  # noqa: E731
    assert controller.client.spin_until(said, 20), node.output()
    assert 'retrying every 0.5 s' in node.output() and node.running()


def test_out_of_range_and_malformed_replies_are_refused_with_the_reason(controller, devices, bridges_launch):
    device, node = devices['camera_bad_replies'], _launched(bridges_launch, 'camera_bad_replies')
    joints = controller.joints['camera_bad_replies']
    assert controller.client.spin_until(lambda: bool(joints), 10), node.output()
    device.status_override = (3.0, 0.0, 0.0)
    reason = 'GetStatus refused: pan position 3.0 is outside the advertised [-1.0, 1.0]'
    assert controller.client.spin_until(lambda: reason in node.output(), 10), node.output()
    count = len(joints)
    controller.client.spin_for(1.0)
    assert len(joints) == count, 'published a refused position'
    device.malformed_status = True
    said = lambda: 'malformed reply to GetStatus refused' in node.output()  # noqa: E731
    assert controller.client.spin_until(said, 10), node.output()
    assert 'lost' not in node.output() and node.running()


def test_sigterm_stops_the_head(controller, devices, bridges_launch):
    device, node = devices['camera'], _launched(bridges_launch, 'camera')
    controller.command_for(0.8, 0.3, 0.0)
    since = time.monotonic()
    os.kill(node.pid(), signal.SIGTERM)
    assert node.wait_for_exit(10) == 0, node.output()
    assert len(device.taken('Stop', since)) == 1
    assert 'head stopped' in node.output()
    assert not device.problems, device.problems


@pytest.mark.launch(fixture=bridges_launch, shutdown=True)
def test_the_other_bridges_exit_with_code_zero_on_sigint(bridges_launch):
    for name, node in zip(NAMES, bridges_launch[1:]):
        if name != 'camera':  # ended by SIGTERM above
            node.assert_stopped_on_sigint()
