"""Helpers for tests that talk to running nodes over DDS."""
import subprocess
import time
from typing import Callable, Dict, List, Optional

import numpy as np
import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from conftest import EXECUTABLES


def start_node(name: str, env: dict, parameters: Dict[str, object], remaps: Optional[List[str]] = None
               ) -> subprocess.Popen:
    """Start an installed executable of the package, as `ros2 run` would, in its own process."""
    args = [str(EXECUTABLES / name), '--ros-args']
    for key, value in parameters.items():
        args += ['-p', f'{key}:={value}']
    for remap in remaps or []:
        args += ['-r', remap]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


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
        raise AssertionError(f'node did not exit on SIGINT:\n{output}')
    return output


class Client:
    """A test-side node in its own context with an executor that spins on demand."""

    def __init__(self, name: str) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def set_parameters(self, node_name: str, values: Dict[str, object], timeout: float = 20.0):
        """Call the node's SetParameters service; returns the list of results."""
        client = self.node.create_client(SetParameters, f'/{node_name}/set_parameters')
        assert self.spin_until(client.service_is_ready, timeout), f'{node_name}/set_parameters not available'
        request = SetParameters.Request(
            parameters=[ParameterMsg(name=k, value=Parameter(k, value=v).get_parameter_value())
                        for k, v in values.items()])
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout), 'set_parameters did not answer'
        self.node.destroy_client(client)
        return future.result().results

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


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
