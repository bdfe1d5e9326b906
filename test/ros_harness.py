"""Helpers for tests that talk to running nodes over DDS, and for the package's command-line tools."""
import pathlib
import subprocess
import time
from typing import Dict, List, Optional, Sequence

import numpy as np
from sensor_msgs.msg import CameraInfo, Image, JointState
from vision_msgs.msg import Detection2D

from conftest import EXECUTABLES
from siamtpn_ros.common.client_node import ClientNode


def start_node(name: str, env: dict, parameters: Dict[str, object], remaps: Optional[List[str]] = None,
               log_path: Optional[str] = None) -> subprocess.Popen:
    """Start an installed executable of the package, as `ros2 run` would, in its own process.

    Only for what launch cannot do (test_node_shutdown signals the node itself); node tests that talk
    to a node use launch_pytest fixtures (launch_helpers).

    Output goes to a pipe, or to `log_path` for nodes that may print more than a pipe holds before
    the test reads it (a full pipe would block the node).
    """
    args = [str(EXECUTABLES / name), '--ros-args']
    for key, value in parameters.items():
        args += ['-p', f'{key}:={value}']
    for remap in remaps or []:
        args += ['-r', remap]
    if log_path is None:
        return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    with open(log_path, 'w') as log:
        process = subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
    process.log_path = log_path
    return process


def detection_at(u: float, v: float, node) -> Detection2D:
    """Return a detection of a 100 px box centred at (u, v), stamped now on `node`'s clock."""
    msg = Detection2D()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.bbox.center.position.x, msg.bbox.center.position.y = float(u), float(v)
    msg.bbox.size_x, msg.bbox.size_y = 100.0, 100.0
    return msg


def run_tool(name: str, *args, env: Optional[dict] = None) -> subprocess.CompletedProcess:
    """Run one of the package's installed command-line tools to its end, as a user runs it; capture output."""
    return subprocess.run([str(EXECUTABLES / name), *map(str, args)], capture_output=True, text=True,
                          timeout=300, env=env)


def bag_test_sequence(folder: pathlib.Path, count: int = 12) -> pathlib.Path:
    """Write the bag tests' procedural sequence (seed 21, 320x240, `count` frames) into `folder`."""
    from siamtpn_core.synthetic import ProceduralSequence
    return ProceduralSequence(21, length=count, size=(240, 320)).write(folder)


def _output(process: subprocess.Popen, text: Optional[str]) -> str:
    log_path = getattr(process, 'log_path', None)
    if log_path is None:
        return text or ''
    with open(log_path, errors='replace') as log:
        return log.read()


def stop_node(process: subprocess.Popen) -> str:
    """Interrupt the node as Ctrl-C would; returns its output. Fails the test if it does not exit."""
    import signal
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        output, _ = process.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
        raise AssertionError(f'node did not exit on SIGINT:\n{_output(process, output)}')
    return _output(process, output)


class Client(ClientNode):
    """A test-side node in its own context with an executor that spins on demand."""

    def set_parameters(self, node_name: str, values: Dict[str, object], timeout: float = 20.0):
        """Call the node's SetParameters service; returns the list of results (fails if no answer)."""
        result = super().set_parameters(node_name, values, timeout)
        assert result is not None, f'{node_name}/set_parameters did not answer'
        return [result]

    def listen_to_simulator(self, qos) -> Dict[str, list]:
        """Collect what ptz_sim_node publishes: image, camera info, joint states and ground truth."""
        got = {name: [] for name in ('image', 'info', 'joints', 'truth')}
        topics = ((Image, '/camera/image_raw', 'image'), (CameraInfo, '/camera/camera_info', 'info'),
                  (JointState, '/joint_states', 'joints'), (Detection2D, '/groundtruth', 'truth'))
        for kind, topic, name in topics:
            self.node.create_subscription(kind, topic, got[name].append, qos)
        return got


def moving_square_sequence(count: int, height: int = 240, width: int = 320, seed: int = 3):
    """Frames (RGB) of a textured square moving over a textured background, and its true boxes."""
    rng = np.random.default_rng(seed)
    background = rng.integers(0, 256, (height // 8, width // 8, 3), dtype=np.uint8)
    background = np.kron(background, np.ones((8, 8, 1), np.uint8))
    target = rng.integers(0, 256, (8, 8, 3), dtype=np.uint8)
    target = np.kron(target, np.ones((5, 5, 1), np.uint8))
    frames, boxes = [], []
    for index in range(count):
        x, y = 60 + (2 * index) % 200, 70 + index % 120
        frame = background.copy()
        frame[y:y + 40, x:x + 40] = target
        frames.append(frame)
        boxes.append((float(x), float(y), 40.0, 40.0))
    return frames, boxes


class HeadCommander:
    """A controller stand-in for the bridge tests.

    It publishes `~/cmd`-style JointState velocities on `cmd` (reliable) and collects each bridge's
    `/<name>/joint_states`.
    """

    def __init__(self, name: str, cmd: str, bridges: Sequence[str]) -> None:
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        self.client = Client(name)
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.publisher = self.client.node.create_publisher(JointState, cmd, reliable)
        self.joints: Dict[str, List[JointState]] = {bridge: [] for bridge in bridges}
        for bridge in bridges:
            topic = f'/{bridge}/joint_states'
            self.client.node.create_subscription(JointState, topic, self.joints[bridge].append, 10)

    def command(self, pan: float, tilt: float, zoom: float = 0.0) -> None:
        """Publish one command as ptz_controller_node does (its joint names, stamped)."""
        msg = JointState(name=['pan_joint', 'tilt_joint', 'zoom_joint'], velocity=[pan, tilt, zoom])
        msg.header.stamp = self.client.node.get_clock().now().to_msg()
        self.publisher.publish(msg)

    def command_for(self, seconds: float, pan: float, tilt: float, zoom: float = 0.0,
                    hz: float = 20.0) -> None:
        """Publish the same command at `hz` for `seconds`, spinning between."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.command(pan, tilt, zoom)
            self.client.spin_for(1.0 / hz)
