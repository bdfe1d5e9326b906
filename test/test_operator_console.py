"""operator_console against ptz_sim_node and tracker_node, over DDS and HTTP, and in a real browser.

The browser test drags a box on the page where /groundtruth says the target is, as an operator would,
and the tracker must follow it; the request test sends what a broken or hostile client would, and the
tracker must go on tracking.
"""
import asyncio
import contextlib
import itertools
import subprocess
import threading
import time
from typing import Optional

import cv2
import numpy as np
import pytest
from sensor_msgs.msg import CompressedImage
from vision_msgs.msg import Detection2D

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from browser_harness import chromium_or_skip
from console_harness import (box_iou, console_address, drag_on_target, post, RELIABLE, request, Scene,
                             shown_frames, stamp_of, TOKEN, view_frames, wait_page)
from ros_harness import Client, start_node
from siamtpn_ros.bags.bag_io import detection_box

RATE_HZ = 15.0
TRACKED_WITHIN_S = 10.0   # of camera time: counted in camera frames, so a loaded machine is not judged


@launch_pytest.fixture(scope='module')
def console_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    # No controller: the head stays still, so the target's sweep is kept inside the view (the default
    # takes it out for half a minute at a time); no look-alikes (the tracker's own test is elsewhere:
    # here it is the console's).
    sim = launch_helpers.LaunchedNode('ptz_sim_node', {'seed': 7, 'rate_hz': RATE_HZ, 'target_speed': 0.3,
                                                       'target_sweep_deg': 12.0, 'distractors': 0})
    tracker = launch_helpers.LaunchedNode('tracker_node', {'threads': 1, 'backend': 'torch'},
                                          remaps=[('image', '/camera/image_raw'),
                                                  ('camera_info', '/camera/camera_info')])
    console = launch_helpers.LaunchedNode('operator_console', {'port': 0, 'token': TOKEN},
                                          remaps=[('image', '/camera/image_raw')])
    # A second console, on a compressed camera of another size, for the same tracker.
    compressed = launch_helpers.LaunchedNode(
        'operator_console',
        {'port': 0, 'compressed': True, 'image_reliability': 'reliable', 'max_width': 640},
        remaps=[('image', '/test/camera'), ('__node', 'compressed_console')])
    return launch_helpers.isolated(ros_env, sim, tracker, console, compressed)


def _shows_a_tracked_box(driver) -> bool:
    return driver.execute_script('return window.consoleShown && window.consoleShown.result && '
                                 "window.consoleShown.result.state === 'TRACKING' && "
                                 '!!window.consoleShown.result.box')


@pytest.mark.launch(fixture=console_launch)
def test_a_box_dragged_on_the_page_is_tracked_and_stop_and_escape_end_it(console_launch, tmp_path) -> None:
    host, port = console_address(console_launch[3])
    driver = chromium_or_skip(tmp_path / 'profile')
    scene = Scene()
    try:
        scene.wait_for_tracker()
        driver.get(f'http://{host}:{port}/?token={TOKEN}')
        wait_page(driver, lambda: view_frames(driver) >= 3, 90, 'the page shows no frames')
        view = driver.find_element('id', 'view')
        frame_w, frame_h = int(view.get_attribute('width')), int(view.get_attribute('height'))
        assert (frame_w, frame_h) == (640, 360)
        shown = view.rect  # the whole frame, its aspect kept, inside the window
        assert shown['width'] / shown['height'] == pytest.approx(640 / 360, rel=0.01)
        assert shown['width'] <= driver.execute_script('return window.innerWidth')

        for ending in ('stop', 'Escape'):
            scene.wait_for_state('IDLE')
            stamp, sent, dragged = drag_on_target(driver, scene)
            assert box_iou(sent, dragged) >= 0.9, (sent, dragged)  # page pixels back to the frame's
            assert box_iou(sent, scene.truth_at(stamp)) >= 0.5, (sent, scene.truth_at(stamp))
            tracked = scene.tracked_on_target(stamp, int(TRACKED_WITHIN_S * RATE_HZ))
            assert scene.spin_until(lambda: 'TRACKING' in scene.states[-3:], 10), scene.states[-5:]
            wait_page(driver, lambda: driver.find_element('id', 'state').text == 'TRACKING', 30,
                      'the page does not show TRACKING')
            if ending == 'stop':
                wait_page(driver, lambda: _shows_a_tracked_box(driver), 30, 'no tracked box drawn')
                driver.save_screenshot(str(tmp_path / 'operator_console.png'))
                driver.find_element('id', 'stop').click()
            else:
                from selenium.webdriver.common.keys import Keys
                driver.find_element('tag name', 'body').send_keys(Keys.ESCAPE)
            scene.wait_for_state('IDLE', 30)
            wait_page(driver, lambda: 'tracking stopped' in driver.find_element('id', 'message').text, 30,
                      f'the page does not say the tracking stopped ({ending})')
            assert tracked.id
        assert (tmp_path / 'operator_console.png').stat().st_size > 10_000
    finally:
        with contextlib.suppress(OSError):  # a failure above must not leave the shared tracker tracking
            post(port, '/api/stop', {})
        driver.quit()
        scene.close()


# --- requests a broken or hostile client sends ------------------------------------------------------------
def _websocket_refusal(port: int, token: Optional[str]) -> int:
    import aiohttp
    try:
        asyncio.run(shown_frames(port, 1, token))
    except aiohttp.WSServerHandshakeError as exc:
        return exc.status
    return 101


@pytest.mark.launch(fixture=console_launch)
def test_malformed_and_unauthenticated_requests_are_refused_and_the_tracker_keeps_tracking(
        console_launch) -> None:
    _, port = console_address(console_launch[3])
    scene = Scene()
    try:
        scene.wait_for_tracker()
        # A client of the API as the page is: the stamp of a frame it was shown, the true box on it.
        for frame in reversed(asyncio.run(shown_frames(port, 5))):
            stamp = (frame['stamp']['sec'], frame['stamp']['nanosec'])
            if scene.truth_at(stamp) is not None:
                break
        x, y, w, h = (round(v) for v in scene.truth_at(stamp))   # integers, as JSON often has them
        target = {'x': x, 'y': y, 'w': w, 'h': h, 'stamp': frame['stamp']}
        status, answer = post(port, '/api/target', target)
        assert status == 200 and 'taken' in answer['message'], answer
        first = scene.tracked_on_target(stamp, int(TRACKED_WITHIN_S * RATE_HZ))

        # The frame the target was drawn on is now older than the tracker's buffer.
        assert scene.spin_until(lambda: scene.frames_after(stamp) > 40, 120)
        flood_began, states_before = scene.frames[-1], len(scene.states)
        json_from_elsewhere = {'Content-Type': 'application/json', 'Origin': 'http://elsewhere.example'}
        nan_box = b'{"x": NaN, "y": 1, "w": 5, "h": 5, "stamp": {"sec": 1, "nanosec": 0}}'
        no_stamp = {k: v for k, v in target.items() if k != 'stamp'}
        refused = [
            (request(port, 'GET', '/', token=None), 401, 'token required'),
            (request(port, 'GET', '/api/status', token='wrong-token-123'), 401, 'wrong token'),
            (post(port, '/api/stop', {}, token=None), 401, 'token required'),
            (post(port, '/api/stop', {}, headers=json_from_elsewhere), 403, 'cross-origin'),
            (post(port, '/api/stop', {}, headers={**json_from_elsewhere, 'Origin': 'null'}), 403, 'origin'),
            (post(port, '/api/target', b'x=1', headers={'Content-Type': 'text/plain'}), 415, 'json'),
            (post(port, '/api/target', b'{"x": 1,'), 400, 'not JSON'),
            (post(port, '/api/target', [1, 2, 3, 4]), 422, 'JSON object'),
            (post(port, '/api/target', dict(target, x='10')), 422, "'x' must be a number"),
            (post(port, '/api/target', dict(target, y=True)), 422, "'y' must be a number"),
            (post(port, '/api/target', nan_box), 422, 'finite'),
            (post(port, '/api/target', dict(target, w=-5)), 422, 'positive'),
            (post(port, '/api/target', no_stamp), 422, 'missing: stamp'),
            (post(port, '/api/target', dict(target, stamp={'sec': 1, 'nanosec': 2})), 422, 'not a frame'),
            (post(port, '/api/target', dict(target, stamp={'sec': 1, 'nanosec': -2})), 422, 'out of range'),
            (post(port, '/api/target', dict(target, x=5000)), 422, 'outside the 640x360 image'),
            (post(port, '/api/target', target), 409, 'draw the box again'),
            (post(port, '/api/target', b'{"x": "' + b'9' * 100_000 + b'"}'), 413, ''),
            (request(port, 'GET', '/api/target'), 405, ''),
            (request(port, 'GET', '/etc/passwd'), 404, ''),
        ]
        for (status, answer), expected, reason in refused:
            assert status == expected and reason in answer.get('error', ''), (expected, reason, answer)
        assert _websocket_refusal(port, None) == 401 and _websocket_refusal(port, 'wrong-token-123') == 401

        # Still the same target, still on it: detections of frames after the flood, on the true box.
        def on_target_after_flood(detection: Detection2D) -> bool:
            stamp = stamp_of(detection)
            truth = scene.truth.get(stamp)
            return stamp > flood_began and detection.id == first.id and truth is not None and \
                box_iou(detection_box(detection), truth) >= 0.5

        def tracked_after_flood() -> bool:
            later = scene.frames_after(flood_began) > 2 * RATE_HZ
            return later and sum(map(on_target_after_flood, scene.detections)) >= 10
        assert scene.spin_until(tracked_after_flood, 120), (scene.states[-5:], scene.detections[-1:])
        assert 'IDLE' not in scene.states[states_before:]   # nothing stopped it
        assert console_launch[3].running() and console_launch[2].running()
        status, answer = post(port, '/api/stop', {})
        assert status == 200 and answer == {'ok': True, 'message': 'tracking stopped'}
        scene.wait_for_state('IDLE', 30)
    finally:
        scene.close()


def _publish_compressed(client: Client, stop: threading.Event) -> None:
    """Publish 1280x720 JPEG frames on /test/camera/compressed at ~10 Hz, every other one garbage."""
    publisher = client.node.create_publisher(CompressedImage, '/test/camera/compressed', RELIABLE)
    rng = np.random.default_rng(5)
    frame = cv2.resize(rng.integers(0, 256, (18, 32, 3), dtype=np.uint8), (1280, 720),
                       interpolation=cv2.INTER_NEAREST)
    jpeg = cv2.imencode('.jpg', frame)[1].tobytes()
    for index in itertools.count():
        if stop.is_set():
            return
        msg = CompressedImage(format='jpeg', data=jpeg if index % 2 else rng.bytes(2000))
        msg.header.stamp = client.node.get_clock().now().to_msg()
        publisher.publish(msg)
        time.sleep(0.1)


@pytest.mark.launch(fixture=console_launch)
def test_compressed_frames_are_shown_and_the_trackers_own_refusal_comes_back(console_launch) -> None:
    _, port = console_address(console_launch[4])
    client, stop = Client('compressed_camera'), threading.Event()
    camera = threading.Thread(target=_publish_compressed, args=(client, stop), daemon=True)
    camera.start()
    try:
        frames = asyncio.run(shown_frames(port, 8, token=None, with_jpeg=True))
        for frame, jpeg in frames:
            assert (frame['width'], frame['height']) == (1280, 720)   # the page draws in the camera's pixels
            assert cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR).shape == (360, 640, 3)
        # Inside this camera's frame, outside the tracker's 640x360 one: tracker_node refuses, and says why.
        status, answer = post(port, '/api/target', {'x': 1000, 'y': 500, 'w': 100, 'h': 100,
                                                    'stamp': frames[-1][0]['stamp']}, token=None)
        assert status == 409 and answer['error'].startswith('~/init refused'), answer
        assert 'outside the 640x360 image' in answer['error'], answer
        assert 'frame not shown' in console_launch[4].output()   # the garbage frames, refused
    finally:
        stop.set()
        camera.join(5)
        client.close()


@pytest.mark.launch(fixture=console_launch, shutdown=True)
def test_every_node_exits_with_code_zero_on_sigint(console_launch) -> None:
    for launched in console_launch[1:]:
        launched.assert_stopped_on_sigint()


def test_serving_other_machines_without_a_token_is_refused_at_start(ros_env) -> None:
    process = start_node('operator_console', ros_env, {'host': '0.0.0.0', 'port': 0})
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 1, output
    assert "set the 'token' parameter" in output, output


def test_help_names_the_parameters() -> None:
    from conftest import EXECUTABLES
    result = subprocess.run([str(EXECUTABLES / 'operator_console'), '--help'], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0 and 'usage' in result.stdout
    assert all(name in result.stdout for name in ('host', 'port', 'token', 'max_fps', 'tracker'))
