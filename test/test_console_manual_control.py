"""Manual pan, tilt, zoom and click-to-centre on the console's page in headless Chromium, with ptz_sim_node.

The whole chain runs as launched: the page, operator_console, ptz_controller_node (the one commander
of the head), ptz_sim_node's head and tracker_node. Held keys must move the simulated head and stop it
within 0.5 s of their release or of the connection's loss, a click must turn it by the angle the
camera's intrinsics give, and manual input while tracking must return the tracker to IDLE first.
"""
import asyncio
import contextlib
import math
import time
from typing import List, Optional, Tuple

import pytest
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import String

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from browser_harness import chromium_or_skip
from console_harness import (console_address, drag_on_target, LATCHED, post, RELIABLE, Scene, shown_frames,
                             TOKEN, view_frames, wait_page)

RATE_HZ = 15.0
SPEED = math.radians(30.0)   # the console's manual_rate_deg_s at zoom 1
STOPPED = 0.05 * SPEED       # a head turning slower than 5 % of the held speed has stopped
DEAD_MAN_S = 0.5
# The simulator renders a due frame before it reads a command: the frame rendering when the zero command
# arrives and the next may still show the old rate; the one after obeys it.
MAX_STOP_FRAMES = 3


@launch_pytest.fixture(scope='module')
def manual_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    # A head that answers within a frame (lag_s): the simulator's lag runs in simulated time, a frame at a
    # time, so a loaded machine's late frames would stretch its 80 ms into half a second of the clock.
    sim = launch_helpers.LaunchedNode('ptz_sim_node', {'seed': 7, 'rate_hz': RATE_HZ, 'target_speed': 0.3,
                                                       'target_sweep_deg': 12.0, 'distractors': 0,
                                                       'lag_s': 0.02},
                                      remaps=[('cmd', '/ptz_controller_node/cmd')])
    tracker = launch_helpers.LaunchedNode('tracker_node', {'threads': 1, 'backend': 'torch'},
                                          remaps=[('image', '/camera/image_raw'),
                                                  ('camera_info', '/camera/camera_info')])
    controller = launch_helpers.LaunchedNode(
        'ptz_controller_node', {'image_width': 640, 'image_height': 360},
        remaps=[('detection', '/tracker_node/detection'), ('tracker_state', '/tracker_node/state'),
                ('tracker_stop', '/tracker_node/stop'), ('camera_info', '/camera/camera_info')])
    console = launch_helpers.LaunchedNode('operator_console', {'port': 0, 'token': TOKEN},
                                          remaps=[('image', '/camera/image_raw')])
    return launch_helpers.isolated(ros_env, sim, tracker, controller, console)


pytestmark = pytest.mark.launch(fixture=manual_launch)


class Head(Scene):
    """The scene, and the head: its measured pose and rates, its commands, the camera's intrinsics."""

    def __init__(self) -> None:
        super().__init__()
        self.poses: List[Tuple[float, JointState]] = []      # (stamp s, message)
        self.commands: List[Tuple[float, JointState]] = []   # (arrival, monotonic)
        self.manual: List[JointState] = []
        self.state_changes: List[Tuple[float, str]] = []     # (arrival, monotonic)
        self.camera: Optional[CameraInfo] = None
        subscribe = self.node.create_subscription
        subscribe(JointState, '/joint_states', lambda m: self.poses.append((_seconds(m), m)), RELIABLE)
        self.command_sub = subscribe(JointState, '/ptz_controller_node/cmd',
                                     lambda m: self.commands.append((time.monotonic(), m)), RELIABLE)
        self.manual_sub = subscribe(JointState, '/ptz_controller_node/manual', self.manual.append, RELIABLE)
        subscribe(String, '/tracker_node/state',
                  lambda m: self.state_changes.append((time.monotonic(), m.data)), LATCHED)
        subscribe(CameraInfo, '/camera/camera_info', lambda m: setattr(self, 'camera', m), RELIABLE)

    def wait_matched(self, timeout: float = 30.0) -> None:
        """Wait until the controller's ~/cmd and the console's manual publishers reach this test.

        The controller is silent while the head is still, so a first message cannot be awaited: a stop
        sent before the match would be missed (fresh-clone CI: 'no stop commanded', the head stopped).
        """
        for subscription in (self.command_sub, self.manual_sub):
            assert self.spin_until(lambda: subscription.get_publisher_count() > 0, timeout), \
                f'no publisher of {subscription.topic_name} matched this test within {timeout:.0f} s'

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def pose(self) -> JointState:
        assert self.spin_until(lambda: self.poses, 30), 'ptz_sim_node publishes no joint_states'
        return self.poses[-1][1]

    def wait_still(self, timeout: float = 20.0) -> JointState:
        """Wait for the head to be at rest and commanded to (every rate under STOPPED); return its pose."""
        def still() -> bool:
            commanded = any(messages and any(messages[-1].velocity)
                            for messages in ([c for _, c in self.commands[-1:]], self.manual[-1:]))
            return len(self.poses) > 2 and not commanded and \
                all(abs(v) < STOPPED / 5 for v in self.poses[-1][1].velocity)
        assert self.spin_until(still, timeout), f'the head keeps moving: {self.pose().velocity}'
        return self.pose()

    def stop_after(self, since: float, timeout: float = 10.0) -> Tuple[float, int, float]:
        """Return when the head was commanded to stop after `since`, in how many frames it did, and when.

        (The zero command's stamp, the camera frames from it until the pan rate stayed under STOPPED, the
        stamp of that frame.) Waits for a second of joint states after the zero command, so that a head
        still turning then fails.
        """
        def zero() -> Optional[float]:
            stops = (_seconds(c) for _, c in self.commands if _seconds(c) > since and not any(c.velocity))
            return next(stops, None)
        assert self.spin_until(lambda: zero() is not None, timeout), f'no stop commanded: {self.trace(since)}'
        commanded = zero()
        assert self.spin_until(lambda: self.poses[-1][0] > commanded + 1.0, timeout), \
            'the simulator stopped publishing joint_states'
        later = [(stamp, msg.velocity[0]) for stamp, msg in self.poses if stamp > commanded]
        moving = [index for index, (_, rate) in enumerate(later) if abs(rate) >= STOPPED]
        frames = moving[-1] + 2 if moving else 1
        return commanded, frames, later[frames - 1][0]

    def trace(self, since: float) -> dict:
        """What happened after `since`: the head's pan rates, the manual and head commands (for failures)."""
        def after(messages) -> list:
            return [(round(_seconds(m) - since, 3), [round(v, 3) for v in m.velocity]) for m in messages
                    if _seconds(m) > since - 0.3]
        return {'poses': after(m for _, m in self.poses), 'manual': after(self.manual),
                'commands': after(m for _, m in self.commands)}

    def hold(self, driver, key: str, seconds: float) -> float:
        """Hold `key` on the page for `seconds`; return when the page saw it released (clock, s)."""
        from selenium.webdriver.common.action_chains import ActionChains
        view = driver.find_element('id', 'view')
        before = view.get_attribute('data-released-at')
        ActionChains(driver).key_down(key).perform()
        self.spin_for(seconds)
        ActionChains(driver).key_up(key).perform()
        wait_page(driver, lambda: view.get_attribute('data-released-at') != before, 10, 'no release seen')
        return int(view.get_attribute('data-released-at')) / 1000.0

    def go_home(self, driver, tolerance_deg: float = 2.0) -> JointState:
        """Turn the head back to pan 0, tilt 0, zoom 1 with the page's keys; return its pose.

        The tests share one launch and turn the head: by a later test the target, which sweeps around
        the home direction, may be out of view. Each hold is timed by the measured offset (rate 30 deg/s
        divided by the zoom), then the head is left to stop and measured again.
        """
        from selenium.webdriver.common.keys import Keys
        tolerance = math.radians(tolerance_deg)
        # On a loaded core a short hold can end before its first command reaches the head: a hold that
        # moved nothing is held twice as long the next time (up to 8x), until one moves the head.
        boost, previous = 1.0, None
        for _ in range(16):
            pose = self.wait_still().position[:3]
            moved = previous is None or max(abs(a - b) for a, b in zip(pose, previous)) > 1e-3
            boost, previous = (1.0 if moved else min(2 * boost, 8.0)), pose
            pan, tilt, zoom = pose
            if zoom > 1.05:
                self.hold(driver, '-', min(1.0, boost * (zoom - 1.0) / 0.4))
            elif abs(pan) > tolerance:
                self.hold(driver, Keys.ARROW_RIGHT if pan > 0 else Keys.ARROW_LEFT,
                          min(1.0, boost * 0.8 * abs(pan) * zoom / SPEED))
            elif abs(tilt) > tolerance:
                self.hold(driver, Keys.ARROW_DOWN if tilt < 0 else Keys.ARROW_UP,
                          min(1.0, boost * 0.8 * abs(tilt) * zoom / SPEED))
            else:
                return self.pose()
        raise AssertionError(f'the head did not come home: pan, tilt, zoom {self.pose().position[:3]}')


def _seconds(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _open_page(launched: launch_helpers.LaunchedNode, profile) -> Tuple[object, Head, int]:
    host, port = console_address(launched)
    driver = chromium_or_skip(profile)
    head = Head()
    try:
        head.wait_for_tracker()
        head.wait_matched()
        driver.get(f'http://{host}:{port}/?token={TOKEN}')
        wait_page(driver, lambda: view_frames(driver) >= 3, 90, 'the page shows no frames')
        wait_page(driver, lambda: 'pan' in driver.find_element('id', 'pose').text, 30, 'no pose shown')
        driver.find_element('tag name', 'footer').click()   # the page has the keyboard's focus
    except BaseException:
        driver.quit()
        head.close()
        raise
    return driver, head, port


@pytest.fixture(scope='module')
def page(manual_launch, tmp_path_factory, event_loop: asyncio.AbstractEventLoop):
    """The console's page open in headless Chromium, showing frames and the head's pose; and the Head."""
    driver, head, port = launch_helpers.while_launch_runs(event_loop, _open_page, manual_launch[4],
                                                          tmp_path_factory.mktemp('profile'))
    yield driver, head, port
    with contextlib.suppress(OSError):
        post(port, '/api/stop', {})
    driver.quit()
    head.close()


def _pose_shown(driver) -> Tuple[float, float, float]:
    pose = driver.execute_script('return window.consolePose')
    return pose['pan_deg'], pose['tilt_deg'], pose['zoom']


def test_holding_arrow_left_turns_the_head_left_and_it_stops_within_half_a_second_of_the_release(
        page, tmp_path) -> None:
    driver, head, _ = page
    from selenium.webdriver.common.keys import Keys
    before = head.wait_still().position[0]
    released = head.hold(driver, Keys.ARROW_LEFT, 1.5)
    commanded, frames, stopped = head.stop_after(released)
    turned = head.pose().position[0] - before
    # Simulated time runs slower than the clock on a loaded machine (a frame late is a frame of time).
    assert math.degrees(turned) > 5, f'turned {math.degrees(turned):.1f} degrees left in 1.5 s at 30 deg/s'
    print(f'release: zero command {commanded - released:.3f} s after it, head stopped '
          f'{stopped - released:.3f} s after it ({frames} frames after the command)')
    assert commanded - released <= DEAD_MAN_S, f'stop commanded {commanded - released:.3f} s after release'
    # Counted in camera frames, so that a loaded machine's slow simulator is not judged.
    assert frames <= MAX_STOP_FRAMES, f'the head took {frames} frames to stop: {head.trace(released)}'
    wait_page(driver, lambda: abs(_pose_shown(driver)[0] - math.degrees(head.pose().position[0])) < 0.5, 10,
              f'the page shows pan {_pose_shown(driver)[0]:.1f}, joint_states say '
              f'{math.degrees(head.pose().position[0]):.1f}')
    driver.save_screenshot(str(tmp_path / 'operator_console_manual.png'))


def test_plus_zooms_in_and_minus_zooms_out(page) -> None:
    driver, head, _ = page
    start = head.wait_still().position[2]
    head.hold(driver, '+', 1.0)
    zoomed = head.wait_still().position[2]
    assert zoomed > start * 1.05, f'zoom {start:.2f} -> {zoomed:.2f} after 1 s of +'
    wait_page(driver, lambda: abs(_pose_shown(driver)[2] - zoomed) < 0.02, 10, 'the page shows other zoom')
    head.hold(driver, '-', 1.5)
    assert head.wait_still().position[2] < zoomed / 1.05, 'minus did not zoom out'


def test_a_click_right_of_centre_turns_the_head_right_by_the_angle_of_the_intrinsics(page, manual_launch):
    driver, head, _ = page
    from selenium.webdriver.common.action_chains import ActionChains
    before = head.wait_still().position[0]
    assert head.spin_until(lambda: head.camera is not None, 10), 'no camera_info'
    fx, cx = head.camera.k[0], head.camera.k[2]
    view = driver.find_element('id', 'view')
    scale = view.rect['width'] / float(view.get_attribute('width'))
    offset = 140.0   # frame pixels right of the centre
    expected = math.atan(offset / fx)
    commands, clicked = len(head.commands), head.now()
    from_centre = round((cx + offset) * scale - view.rect['width'] / 2)   # the element's centre, CSS pixels
    ActionChains(driver).move_to_element_with_offset(view, from_centre, 0).click().perform()
    wait_page(driver, lambda: view.get_attribute('data-centred'), 10, 'the click was not taken as one')
    assert head.spin_until(lambda: any(any(c.velocity) for _, c in head.commands[commands:]), 10), \
        'the click never moved the head'
    assert head.spin_until(lambda: not any(head.commands[-1][1].velocity), 10), 'the move never ended'
    turned = before - head.wait_still().position[0]   # to the right: pan decreases
    print(f'click {offset:g} px right of centre: turned {math.degrees(turned):.2f} degrees right for '
          f'{math.degrees(expected):.2f}')
    assert turned == pytest.approx(expected, rel=0.3), \
        f'turned {math.degrees(turned):.2f} degrees right for {math.degrees(expected):.2f}: ' \
        f'{manual_launch[3].output()[-1500:]} {head.trace(clicked)}'


def test_manual_input_while_tracking_returns_the_tracker_to_idle_first(page) -> None:
    driver, head, _ = page
    from selenium.webdriver.common.keys import Keys
    head.wait_for_state('IDLE')
    head.go_home(driver)   # the tests before turned and zoomed the head: bring the target back into view
    drag_on_target(driver, head)
    head.wait_for_state('TRACKING', 30)
    pressed, before = time.monotonic(), head.pose().position[0]
    head.hold(driver, Keys.ARROW_RIGHT, 1.5)
    head.wait_for_state('IDLE', 10)
    idle_at = next(t for t, state in head.state_changes if t >= pressed and state == 'IDLE')
    manual = [t for t, c in head.commands if t >= pressed and c.velocity[0] < -0.05 and
              c.velocity[1] == 0.0 and c.velocity[2] == 0.0]
    assert manual, 'the held ArrowRight never reached the head'
    # Two topics reach this test in no fixed order between them: 50 ms of slack for the delivery.
    assert manual[0] >= idle_at - 0.05, f'a manual command reached the head {idle_at - manual[0]:.3f} s early'
    assert head.wait_still().position[0] < before, 'the head did not turn right'
    wait_page(driver, lambda: driver.find_element('id', 'state').text == 'IDLE', 10, 'the page is not IDLE')


def test_a_dropped_connection_mid_press_stops_the_head(page) -> None:
    driver, head, _ = page
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.keys import Keys
    head.wait_still()
    ActionChains(driver).key_down(Keys.ARROW_LEFT).perform()
    try:
        assert head.spin_until(lambda: head.pose().velocity[0] > 0.5 * SPEED, 10), 'ArrowLeft moves nothing'
        manual_before = len(head.manual)
        driver.execute_cdp_cmd('Network.enable', {})
        driver.execute_cdp_cmd('Network.emulateNetworkConditions', {
            'offline': True, 'latency': 0, 'downloadThroughput': -1, 'uploadThroughput': -1})
        dropped = head.now()
        commanded, frames, stopped = head.stop_after(dropped - 0.05)
        last_input = _seconds(head.manual[-1])
        assert len(head.manual) > manual_before or last_input <= dropped
        print(f'drop: last manual command {dropped - last_input:.3f} s before it; zero command '
              f'{commanded - last_input:.3f} s and head stopped {stopped - last_input:.3f} s after it '
              f'({frames} frames after the zero)')
        assert commanded - last_input <= DEAD_MAN_S, \
            f'the head was commanded {commanded - last_input:.3f} s after the last input'
        assert frames <= MAX_STOP_FRAMES, f'the head took {frames} frames to stop: {head.trace(last_input)}'
    finally:
        driver.execute_cdp_cmd('Network.emulateNetworkConditions', {
            'offline': False, 'latency': 0, 'downloadThroughput': -1, 'uploadThroughput': -1})
        ActionChains(driver).key_up(Keys.ARROW_LEFT).perform()   # (the key still held moves the head again)
        head.wait_still()


def test_malformed_out_of_range_and_unauthenticated_manual_commands_are_refused_never_reaching_the_head(page):
    _, head, port = page
    head.wait_still()
    published = len(head.manual)
    from_elsewhere = {'Content-Type': 'application/json', 'Origin': 'http://elsewhere.example'}
    refused = [
        (post(port, '/api/manual', {'pan': 1, 'tilt': 0, 'zoom': 0}, token=None), 401, 'token required'),
        (post(port, '/api/manual', {'pan': 1, 'tilt': 0, 'zoom': 0}, headers=from_elsewhere), 403, 'origin'),
        (post(port, '/api/manual', b'pan=1', headers={'Content-Type': 'text/plain'}), 415, 'json'),
        (post(port, '/api/manual', b'{"pan": 1,'), 400, 'not JSON'),
        (post(port, '/api/manual', {'pan': 1.5, 'tilt': 0, 'zoom': 0}), 422, 'in [-1, 1]'),
        (post(port, '/api/manual', {'pan': 0, 'tilt': -2, 'zoom': 0}), 422, 'in [-1, 1]'),
        (post(port, '/api/manual', {'pan': '1', 'tilt': 0, 'zoom': 0}), 422, "'pan' must be a number"),
        (post(port, '/api/manual', b'{"pan": NaN, "tilt": 0, "zoom": 0}'), 422, 'finite'),
        (post(port, '/api/manual', {'pan': 1, 'tilt': 0}), 422, 'missing: zoom'),
        (post(port, '/api/manual', {'pan': 1, 'tilt': 0, 'zoom': 0, 'speed': 9}), 422, 'unknown: speed'),
        (post(port, '/api/centre', {'x': 1, 'y': 1, 'stamp': {'sec': 1, 'nanosec': 0}}), 422, 'not a frame'),
        (post(port, '/api/centre', {'x': 100, 'y': 100}), 422, 'missing: stamp'),
    ]
    for (status, answer), expected, reason in refused:
        assert status == expected and reason in answer.get('error', ''), (expected, reason, answer)
    shown = asyncio.run(shown_frames(port, 1))[-1]['stamp']   # a frame the console showed; outside it
    status, answer = post(port, '/api/centre', {'x': 5000, 'y': 100, 'stamp': shown})
    assert status == 422 and 'outside the 640x360 frame' in answer['error'], answer
    head.spin_for(0.5)   # anything that did get through would be on ~/manual by now
    # (A zero may come: the view's WebSocket above closing releases the head.)
    assert not [m for m in head.manual[published:] if any(m.velocity)], 'a refused command reached ~/manual'
    assert all(abs(v) < STOPPED / 5 for v in head.pose().velocity), 'the head moved'
