"""The README's and docs' ROS commands as a user types them, through the real `ros2` CLI and `ros2 launch`.

Each command is taken from the text of README.md or a page of docs/ (an edit that breaks a command
breaks a test; the README is searched first, then docs/ in name order);
only placeholders (SEQ_DIR, CKPT, the example box) are filled in. Every process runs in a session of
its own with its own ROS_DOMAIN_ID, ROS_HOME and loopback discovery; `ros2 run` and `ros2 launch` are
signalled as a group (`ros2 run` does not forward signals to the node it starts).
"""
import json
import math
import os
import pathlib
import re
import shlex
import signal
import subprocess
import sys
import time
from typing import Optional

import pytest
import yaml

from conftest import ROOT, SEQUENCES, VENV, require

ROS2 = VENV / 'bin' / 'ros2'
VENDOR = ROOT.parent / 'shared' / 'vendor' / 'ros2-jazzy'
HELPERS = pathlib.Path(__file__).parent / 'helpers'
STALE_DETECTION_S = 5.0  # the MAVLink test's timeout_s for ptz_controller_node (see there)


DOCUMENTS = [ROOT / 'README.md'] + sorted((ROOT / 'docs').rglob('*.md'))


def readme_command(prefix: str) -> str:
    """The first line (in a bash block of the README, then docs/) that starts with `prefix`, uncommented."""
    for document in DOCUMENTS:
        for block in re.findall(r'```bash\n(.*?)```', document.read_text(), re.S):
            for line in block.splitlines():
                if line.startswith(prefix):
                    return re.sub(r'\s+#.*$', '', line).rstrip(' &')
    raise AssertionError(f'no command in README.md or docs/ starts with {prefix!r}')


# Not launch_pytest: the README's own `ros2 run` and `ros2 launch` lines, as a user types them, are tested.
@pytest.fixture()
def cli(ros_env, tmp_path):
    """Run README commands with the real ros2; yields a helper object; stops everything at the end."""
    if not ROS2.exists():
        pytest.skip(f'the ros2 CLI is not installed: {VENDOR} is absent (scripts/setup_env.sh installs it)')
    env = dict(ros_env, AMENT_PREFIX_PATH=str(VENV), ROS_HOME=str(tmp_path / 'ros_home'),
               PATH=f'{VENV / "bin"}:{os.environ["PATH"]}')
    helper = Cli(env, tmp_path)
    yield helper
    helper.close()


class Cli:
    """Starts and runs commands the way a shell does, each in its own session."""

    def __init__(self, env: dict, folder: pathlib.Path) -> None:
        self.env, self.folder, self.background = env, folder, []

    def run(self, command: str, timeout: float = 60) -> subprocess.CompletedProcess:
        return subprocess.run(shlex.split(command), env=self.env, capture_output=True, text=True,
                              timeout=timeout, cwd=self.folder)

    def start(self, command, name: str) -> subprocess.Popen:
        args = shlex.split(command) if isinstance(command, str) else command
        log = open(self.folder / f'{name}.log', 'w')
        process = subprocess.Popen(args, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                   start_new_session=True, cwd=self.folder)
        process.log_path = self.folder / f'{name}.log'
        self.background.append(process)
        return process

    def until(self, command: str, accept, timeout: float = 60) -> subprocess.CompletedProcess:
        """Repeat a command until `accept(result)` (the daemon and discovery take a moment)."""
        deadline = time.monotonic() + timeout
        while True:
            result = self.run(command)
            if accept(result) or time.monotonic() > deadline:
                return result
            time.sleep(1.0)

    def interrupt(self, process: subprocess.Popen, timeout: float = 15) -> int:
        """Ctrl-C to the process group, as a terminal sends it; the exit code."""
        os.killpg(process.pid, signal.SIGINT)
        try:
            return process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            raise AssertionError(f'{process.args} still running {timeout} s after Ctrl-C:\n'
                                 f'{process.log_path.read_text()[-3000:]}')

    def close(self) -> None:
        for process in self.background:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()
        subprocess.run([str(ROS2), 'daemon', 'stop'], env=self.env, capture_output=True, timeout=30)


def _frames(cli: Cli, sequence: pathlib.Path, topic: str = '/camera/image_raw') -> pathlib.Path:
    """Start the camera stand-in (first frame until the returned file exists); return that file."""
    go = cli.folder / 'go'
    cli.start([sys.executable, str(HELPERS / 'frame_publisher.py'), str(sequence), topic, str(go)], 'camera')
    return go


def _box_command(box) -> str:
    template = readme_command('ros2 param set /tracker_node target_box "[4')
    return template.replace('[410, 230, 60, 120]', '[' + ', '.join(str(int(round(v))) for v in box) + ']')


def _echoed(text: str) -> Optional[dict]:
    """The first message `ros2 topic echo` printed, as YAML.

    Echo also prints a best-effort subscription's lost-message events as blocks of their own
    ("A message was lost!!! ... ---"): not messages, so they are skipped.
    """
    for block in text.split('---'):
        if block.strip() and not block.lstrip().startswith('A message was lost'):
            return yaml.safe_load(block)
    return None


def _echo_detection(cli: Cli, timeout: float = 60) -> dict:
    result = cli.run(readme_command('ros2 topic echo --once /tracker_node/detection'), timeout=timeout)
    assert result.returncode == 0, result.stderr
    return _echoed(result.stdout)


def _visible_truth(cli: Cli, timeout: float = 90) -> dict:
    """The simulator's ground truth once the target is in view (under load it may have drifted out)."""
    def visible(result) -> bool:
        truth = _echoed(result.stdout) if result.returncode == 0 else None
        return bool(truth and truth['results'] and truth['bbox']['size_x'] > 0)
    result = cli.until('ros2 topic echo --once /groundtruth', visible, timeout=timeout)
    assert visible(result), f'the target never came into view: {result.stdout[:500]} {result.stderr[-500:]}'
    return _echoed(result.stdout)


def test_ros2_run_param_topic_and_service_as_the_readme_says(cli):
    sequence = require(SEQUENCES / 'vot_bag', 'real evaluation sequence')
    truth = [tuple(float(v) for v in line.split(',')) for line in
             (sequence / 'groundtruth.txt').read_text().splitlines()]
    run = readme_command('ros2 run siamtpn_ros tracker_node --ros-args -r image:=')
    node = cli.start(run, 'tracker_node')
    backend = cli.until(readme_command('ros2 param get /tracker_node backend'), lambda r: 'auto' in r.stdout)
    assert 'String value is: auto' in backend.stdout, backend.stdout + backend.stderr
    # Each ros2 command is a new process that discovers the graph anew: on a loaded core the set that
    # follows a successful get can still answer 'Node not found' (CI, 2026-12-24).
    refused = cli.until(_box_command(truth[0]), lambda r: 'Node not found' not in r.stderr)
    assert refused.returncode == 0  # ros2 param set exits 0 and says why on stderr
    assert 'Setting parameter failed' in refused.stderr and 'no frame received yet' in refused.stderr
    go = _frames(cli, sequence)
    taken = cli.until(_box_command(truth[0]), lambda r: 'Set parameter successful' in r.stdout, timeout=30)
    assert 'Set parameter successful' in taken.stdout, taken.stderr
    echo = cli.start(readme_command('ros2 topic echo --once /tracker_node/detection').split() +
                     ['--qos-reliability', 'reliable'], 'echo')
    # The camera repeats the first frame until `go`. Once the echo has its detection (and exited) or
    # is subscribed, the sequence moves on: the echoed box is of the first frame or one just after.

    def listening(result) -> bool:
        return echo.poll() is not None or 'Subscription count: 1' in result.stdout
    info = cli.until('ros2 topic info /tracker_node/detection', listening, timeout=60)
    assert listening(info), info.stdout + info.stderr
    go.touch()
    assert echo.wait(timeout=60) == 0
    detection = _echoed(echo.log_path.read_text())
    centre = detection['bbox']['center']['position']
    x, y, w, h = truth[1]
    assert abs(centre['x'] - (x + w / 2)) < 0.5 * w and abs(centre['y'] - (y + h / 2)) < 0.5 * h, detection
    stopped = cli.run(readme_command('ros2 service call /tracker_node/stop'))
    assert stopped.returncode == 0 and 'success=True' in stopped.stdout, stopped.stdout + stopped.stderr
    assert cli.interrupt(node) == 0
    log = node.log_path.read_text()
    assert 'loading the default model' in log and 'tracking stopped' in log


def _pick_until_tracked(cli: Cli, launch: subprocess.Popen, picks: int = 4) -> dict:
    """Pick the simulated target by its ground truth until a detection is echoed; return it.

    The box read from /groundtruth is a few seconds old when the node takes it (each ros2 command
    starts a process); on a loaded machine the target may have moved off it, and the operator picks
    again.
    """
    for _ in range(picks):
        b = _visible_truth(cli)['bbox']
        box = (b['center']['position']['x'] - b['size_x'] / 2, b['center']['position']['y'] - b['size_y'] / 2,
               b['size_x'], b['size_y'])
        taken = cli.until(_box_command(box), lambda r: 'Set parameter successful' in r.stdout, timeout=30)
        assert 'Set parameter successful' in taken.stdout, taken.stderr
        try:
            return _echo_detection(cli, timeout=20)
        except subprocess.TimeoutExpired:
            continue
    raise AssertionError(f'no detection after {picks} picks:\n' + launch.log_path.read_text()[-3000:])


def test_ros2_launch_ptz_sim_tracks_and_ctrl_c_stops_every_node(cli):
    launch = cli.start(readme_command('ros2 launch siamtpn_ros ptz_sim.launch.py'), 'launch')
    expected = {'/ptz_sim_node', '/tracker_node', '/ptz_controller_node'}
    nodes = cli.until('ros2 node list', lambda r: expected <= set(r.stdout.split()), timeout=90)
    assert expected <= set(nodes.stdout.split()), nodes.stdout + launch.log_path.read_text()[-2000:]
    detection = _pick_until_tracked(cli, launch)
    assert detection['bbox']['size_x'] > 0
    assert cli.interrupt(launch, timeout=20) == 0
    log = launch.log_path.read_text()
    assert log.count('process has finished cleanly') == 3, log[-3000:]


def test_ros2_launch_siamtpn_starts_both_nodes_and_stops_on_ctrl_c(cli):
    launch = cli.start(readme_command('ros2 launch siamtpn_ros siamtpn.launch.py'), 'launch')
    expected = {'/tracker_node', '/ptz_controller_node'}
    nodes = cli.until('ros2 node list', lambda r: expected <= set(r.stdout.split()), timeout=90)
    assert expected <= set(nodes.stdout.split()), nodes.stdout + launch.log_path.read_text()[-2000:]
    assert cli.interrupt(launch, timeout=20) == 0
    log = launch.log_path.read_text()
    assert log.count('process has finished cleanly') == 2, log[-3000:]


def test_the_readme_bag_session(cli, tmp_path):
    from siamtpn_core.checkpoint import DEFAULT_MODEL
    sequence = require(SEQUENCES / 'vot_bag', 'real evaluation sequence')
    fill = {'SEQ_DIR': str(sequence), 'CKPT': str(DEFAULT_MODEL)}

    def command(prefix: str) -> str:
        text = readme_command(prefix)
        for placeholder, value in fill.items():
            text = text.replace(placeholder, value)
        return re.sub(r'\s\[[^]]*\]', '', text)  # the optional arguments in brackets

    made = cli.run(command('ros2 run siamtpn_ros seq2bag'), timeout=300)
    assert made.returncode == 0, made.stderr
    node = cli.start(command('ros2 run siamtpn_ros tracker_node --ros-args -p weights:=CKPT'), 'tracker_node')
    replay = cli.run(command('ros2 run siamtpn_ros bag_replay'), timeout=600)
    assert replay.returncode == 0, replay.stdout + replay.stderr + node.log_path.read_text()[-2000:]
    assert cli.interrupt(node) == 0
    evaluated = cli.run(command('ros2 run siamtpn_ros evaluate'), timeout=300)
    assert evaluated.returncode == 0, evaluated.stderr
    rows = json.loads((tmp_path / 'eval' / 'summary.json').read_text())
    # every frame replayed and scored; the default model follows the bag for a good part of it
    assert rows[0]['frames'] == 196 and rows[0]['auc'] > 0.2 and rows[0]['fps'] > 0, rows
    assert (tmp_path / 'eval' / 'out_bag').is_dir() or list((tmp_path / 'eval').glob('*.png')), rows


def test_the_digital_ptz_session_of_the_docs(cli):
    """docs/ptz_control.md's three lines: launch over a recording, pick on the held frame, play."""
    sequence = require(SEQUENCES / 'uav_boat1', 'real evaluation sequence')
    launch = cli.start(readme_command('ros2 launch siamtpn_ros ptz_sim.launch.py sequence:=')
                       .replace('SEQ_DIR', str(sequence)), 'launch')
    expected = {'/ptz_sim_node', '/tracker_node', '/ptz_controller_node'}
    nodes = cli.until('ros2 node list', lambda r: expected <= set(r.stdout.split()), timeout=90)
    assert expected <= set(nodes.stdout.split()), nodes.stdout + launch.log_path.read_text()[-2000:]
    b = _visible_truth(cli)['bbox']  # the held first frame's true box, in the window
    box = [round(v) for v in (b['center']['position']['x'] - b['size_x'] / 2,
                              b['center']['position']['y'] - b['size_y'] / 2, b['size_x'], b['size_y'])]
    pick = readme_command('ros2 param set /tracker_node target_box "[x')
    taken = cli.until(pick.replace('[x, y, w, h]', '[' + ', '.join(map(str, box)) + ']'),
                      lambda r: 'Set parameter successful' in r.stdout, timeout=30)
    assert 'Set parameter successful' in taken.stdout, taken.stdout + taken.stderr
    played = cli.run(readme_command('ros2 service call /ptz_sim_node/play'))
    assert played.returncode == 0 and 'success=True' in played.stdout, played.stdout + played.stderr
    assert _echo_detection(cli)['bbox']['size_x'] > 0
    assert cli.interrupt(launch, timeout=20) == 0


def test_ros2_launch_with_the_mavlink_bridge_drives_a_vehicle_and_releases_it(cli):
    """The README's simulated loop mirrored onto a (loopback) MAVLink gimbal: the controller's commands."""
    vehicles = pytest.importorskip('mavlink_vehicle', reason='pymavlink is not installed')
    vehicle = vehicles.Vehicle(vehicles.free_udp_port())
    configure = vehicles.mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE
    try:
        command = readme_command('ros2 launch siamtpn_ros ptz_sim.launch.py bridge:=mavlink')
        launch = cli.start(command.replace('127.0.0.1:14555', f'127.0.0.1:{vehicle.port}'), 'launch')
        assert vehicle.wait_for(lambda: bool(vehicle.commands(configure)), 90), launch.log_path.read_text()
        # The controller never acts on a detection older than its timeout_s (0.5 s). Beside a training
        # run (load 8-13 on 2 cores) the tracker's detections arrive 0.8-2.3 s after their image, and
        # the head rightly stays still, before 728e9e1 as after it. This test is of the bridge (control
        # taken, the controller's rates sent, the pose mirrored, control released), not of the loop's
        # latency (test_ptz_closed_loop's): the controller is told to act on older detections.
        relaxed = cli.until(f'ros2 param set /ptz_controller_node timeout_s {STALE_DETECTION_S}',
                            lambda r: 'Set parameter successful' in r.stdout, timeout=60)
        assert 'Set parameter successful' in relaxed.stdout, relaxed.stdout + relaxed.stderr
        _pick_until_tracked(cli, launch)
        moving = lambda: any(m.pitch_rate or m.yaw_rate  # noqa: E731
                             for m in vehicle.messages('GIMBAL_MANAGER_SET_PITCHYAW'))
        assert vehicle.wait_for(moving, 30), (
            'no GIMBAL_MANAGER_SET_PITCHYAW with a rate in 30 s after the tracker took the target:\n'
            + launch.log_path.read_text()[-3000:])
        pose = cli.until('ros2 topic echo --once /mavlink_gimbal_bridge/joint_states',
                         lambda r: r.returncode == 0 and 'pan_joint' in r.stdout, timeout=30)
        assert _echoed(pose.stdout)['position'] == pytest.approx([-0.4, 0.3], abs=1e-5)  # the vehicle's
        since = time.monotonic()
        assert cli.interrupt(launch, timeout=20) == 0
        log = launch.log_path.read_text()
        assert re.search(r'\[mavlink_gimbal_bridge-\d\]: process has finished cleanly', log), log[-3000:]
        assert [c.param1 for c in vehicle.commands(configure, since)] == [-3.0], 'control not released'
    finally:
        vehicle.close()


def test_ros2_launch_with_the_onvif_bridge_reads_the_camera_and_stops_it(cli):
    """The README's ONVIF line against a loopback ONVIF device (its own host, port, user, password)."""
    devices = pytest.importorskip('onvif_device', reason='onvif-zeep-async is not installed')
    device = devices.OnvifDevice('admin', 'secret')
    try:
        line = readme_command('ONVIF_PASSWORD=secret ros2 launch siamtpn_ros siamtpn.launch.py')
        assignment, command = line.split(' ', 1)
        cli.env[assignment.split('=')[0]] = assignment.split('=', 1)[1]
        here = f'camera_host:=127.0.0.1 camera_port:={device.port}'
        command = command.replace('camera_host:=192.168.1.64', here)
        launch = cli.start(command, 'launch')
        expected = {'/tracker_node', '/ptz_controller_node', '/onvif_ptz_bridge'}
        nodes = cli.until('ros2 node list', lambda r: expected <= set(r.stdout.split()), timeout=90)
        assert expected <= set(nodes.stdout.split()), nodes.stdout + launch.log_path.read_text()[-2000:]
        pose = cli.until('ros2 topic echo --once /joint_states',
                         lambda r: r.returncode == 0 and 'pan_joint' in r.stdout, timeout=30)
        assert _echoed(pose.stdout)['position'][:2] == pytest.approx([-math.pi / 2, -math.pi / 8])
        since = time.monotonic()
        assert cli.interrupt(launch, timeout=20) == 0
        log = launch.log_path.read_text()
        assert re.search(r'\[onvif_ptz_bridge-\d\]: process has finished cleanly', log), log[-3000:]
        assert device.taken('Stop', since) and not device.problems, device.problems
        assert 'secret' not in log
    finally:
        device.close()


def _free_port() -> int:
    import socket
    with socket.socket() as probe:
        probe.bind(('127.0.0.1', 0))
        return probe.getsockname()[1]


def _console_answers(port: int, timeout: float = 90) -> dict:
    """GET the console's status until it answers (and the tracker, if one runs, is heard); return it."""
    import urllib.request
    deadline = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(f'http://127.0.0.1:{port}/api/status', timeout=5) as response:
                status = json.loads(response.read())
            with urllib.request.urlopen(f'http://127.0.0.1:{port}/', timeout=5) as response:
                page = response.read().decode()
            return dict(status, page=page)
        except OSError:
            assert time.monotonic() < deadline, f'the console on port {port} never answered'
            time.sleep(1.0)


def test_ros2_run_operator_console_serves_the_page(cli):
    # The README's line; the port is one free here (8080 may be taken on a CI machine).
    port = _free_port()
    node = cli.start(readme_command('ros2 run siamtpn_ros operator_console') + f' -p port:={port}', 'console')
    answer = _console_answers(port)
    assert 'id="view"' in answer['page'] and 'id="stop"' in answer['page']
    assert answer['tracker_seen'] is False   # no tracker runs: the page says so
    assert cli.interrupt(node) == 0
    assert f'http://127.0.0.1:{port}/' in node.log_path.read_text()


def test_ros2_launch_ptz_sim_with_the_console(cli):
    port = _free_port()
    launch = cli.start(readme_command('ros2 launch siamtpn_ros ptz_sim.launch.py console:=true')
                       + f' console_port:={port}', 'launch')
    expected = {'/ptz_sim_node', '/tracker_node', '/ptz_controller_node', '/operator_console'}
    nodes = cli.until('ros2 node list', lambda r: expected <= set(r.stdout.split()), timeout=90)
    assert expected <= set(nodes.stdout.split()), nodes.stdout + launch.log_path.read_text()[-2000:]
    deadline = time.monotonic() + 90
    while not _console_answers(port)['tracker_seen']:
        assert time.monotonic() < deadline, 'the console never heard the tracker'
        time.sleep(1.0)
    assert cli.interrupt(launch, timeout=20) == 0
    log = launch.log_path.read_text()
    assert log.count('process has finished cleanly') == 4, log[-3000:]
