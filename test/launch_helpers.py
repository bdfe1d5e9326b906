"""The package's nodes started by launch_pytest fixtures, as `ros2 launch` starts them, in the test's domain.

A test module declares its launch fixture with `launch_pytest.fixture` (the decorator must sit in the
test module: for module scope it adds launch's own fixtures there) and returns `isolated(ros_env,
node, ...)`; the tests marked `pytest.mark.launch(fixture=...)` then run while launch drives the
nodes. What launch saw of each node (pid, output, exit code, how long it took to stop) is on its
`LaunchedNode`.
"""
import asyncio
import functools
import os
import time
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple, TypeVar, Union

import pytest

pytest.importorskip('launch_pytest', reason='launch_pytest is not installed (a stock Jazzy install has it; '
                    'scripts/setup_env.sh installs it from ../shared/vendor/ros2-jazzy when that is there)')

from launch import LaunchDescription  # noqa: E402 (only once launch_pytest is known to be there)
from launch.actions import ExecuteProcess, GroupAction, RegisterEventHandler  # noqa: E402
from launch.actions import SetEnvironmentVariable  # noqa: E402
from launch.actions import UnsetEnvironmentVariable  # noqa: E402
from launch.event_handlers import OnProcessExit, OnShutdown  # noqa: E402
from launch_pytest.actions import ReadyToTest  # noqa: E402
from launch_ros.actions import Node  # noqa: E402

from tracker_harness import encode, tracker_parameters, TrackerClient  # noqa: E402

T = TypeVar('T')
# What a launch fixture returns: its launch description, then the LaunchedNodes (and anything the test needs).
LaunchFixture = Tuple[LaunchDescription, ...]
# What each launched process gets from the test's isolated environment (conftest.ros_env).
ISOLATION = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'FASTRTPS_DEFAULT_PROFILES_FILE', 'ROS_HOME',
             'PYTHONUNBUFFERED', 'ROS_PYTHON_CHECK_FIELDS')
# launch sends SIGINT first and SIGTERM only after this long: a node still up then did not stop on SIGINT.
SIGINT_GRACE_S = 20.0


class LaunchedNode:
    """One of the package's executables as a launch_ros Node, and what launch saw of it."""

    def __init__(self, executable: str, parameters: Optional[Dict[str, object]] = None,
                 remaps: Sequence[Tuple[str, str]] = (), cmd: Optional[List[str]] = None,
                 name: Optional[str] = None) -> None:
        """`cmd`, if given, runs that command (a helper node of the tests) instead of `executable`.

        `name` renames the node (several of one executable in one launch).
        """
        self.executable = executable
        options = dict(cached_output=True, sigterm_timeout=str(SIGINT_GRACE_S))
        if cmd is None:
            if name is not None:
                options['name'] = name
            self.action = Node(package='siamtpn_ros', executable=executable,
                               parameters=[dict(parameters or {})], remappings=list(remaps), **options)
        else:
            self.action = ExecuteProcess(cmd=cmd, name=executable, **options)
        self.shutdown_at: Optional[float] = None  # when launch began to shut down (monotonic)
        self.exited_at: Optional[float] = None

    def entities(self) -> List[object]:
        """Return the node's action and the handlers that time its exit against launch's shutdown."""
        def exited(event, context) -> None:
            self.exited_at = time.monotonic()

        def shutting_down(event, context) -> None:
            if self.shutdown_at is None:
                self.shutdown_at = time.monotonic()
        return [self.action,
                RegisterEventHandler(OnProcessExit(target_action=self.action, on_exit=exited)),
                RegisterEventHandler(OnShutdown(on_shutdown=shutting_down))]

    @property
    def return_code(self) -> Optional[int]:
        """Return the exit code, None while it runs."""
        return self.action.return_code

    def running(self) -> bool:
        """Tell whether the process has started and not exited."""
        return self.action.process_details is not None and self.action.return_code is None

    def pid(self, timeout: float = 30.0) -> int:
        """Return the process id, waiting for the start if need be."""
        deadline = time.monotonic() + timeout
        while 'pid' not in (self.action.process_details or {}):
            assert time.monotonic() < deadline, f'{self.executable} did not start in {timeout:.0f} s'
            time.sleep(0.05)
        return self.action.process_details['pid']

    def output(self) -> str:
        """Return what the process wrote so far, stdout then stderr (where ROS logging goes)."""
        return self.action.get_stdout() + self.action.get_stderr()

    def wait_for_exit(self, timeout: float) -> Optional[int]:
        """Wait for a process that ends by itself; return its exit code (None if still running)."""
        deadline = time.monotonic() + timeout
        while self.return_code is None and time.monotonic() < deadline:
            time.sleep(0.05)
        return self.return_code

    def assert_stopped_on_sigint(self) -> str:
        """After launch's shutdown: assert the node exited on its SIGINT with code 0; return its output."""
        output = self.output()
        assert self.exited_at is not None and self.shutdown_at is not None, f'{self.executable} never exited'
        took = self.exited_at - self.shutdown_at
        assert took < SIGINT_GRACE_S, f'{self.executable} did not exit on SIGINT ({took:.1f} s):\n{output}'
        assert self.return_code == 0, f'{self.executable} exited with {self.return_code}:\n{output[-2000:]}'
        return output


def isolated(ros_env: dict, *nodes: LaunchedNode) -> LaunchFixture:
    """Return a launch fixture's value: the description starting `nodes` in `ros_env`'s domain, the nodes.

    The environment is set in a scope of its own, so it reaches the launched processes and nothing else.
    """
    environment = [SetEnvironmentVariable(key, ros_env[key]) for key in ISOLATION]
    environment.append(UnsetEnvironmentVariable('ROS_LOCALHOST_ONLY'))
    entities = [entity for node in nodes for entity in node.entities()]
    description = LaunchDescription([GroupAction([*environment, *entities], scoped=True), ReadyToTest()])
    return (description, *nodes)


def tracker(weights: Optional[Union[str, os.PathLike]], **parameters) -> LaunchedNode:
    """Return tracker_node with the tracker tests' parameters (`tracker_parameters`), fed on /test/image."""
    return LaunchedNode('tracker_node', tracker_parameters(weights, **parameters),
                        remaps=[('image', '/test/image')])


def robust_tracker(**parameters) -> LaunchedNode:
    """Return tracker_node in robust mode at its own thresholds (the core tracker's), fed on /test/image."""
    return LaunchedNode('tracker_node', {'backend': 'torch', 'tracker_mode': 'robust',
                                         'image_reliability': 'reliable', 'max_frame_age_ms': 0.0,
                                         **parameters},
                        remaps=[('image', '/test/image')])


class LaunchedTracker(TrackerClient):
    """The tracker tests' client (`TrackerClient`) of a launched tracker_node, and what launch saw of it."""

    def __init__(self, launched: LaunchedNode) -> None:
        self.launched = launched
        super().__init__(launched.output)

    def states(self, frames: Sequence[object], box: Sequence[float]) -> List[str]:
        """Feed `frames` in lockstep, the target set to `box` on the first; the state after each later one."""
        self.publish(encode(frames[0], 'rgb8'))
        ok, reason = self.set_target(list(box))
        assert ok, reason
        return [self.publish(encode(frame, 'rgb8'))['state'] for frame in frames[1:]]


def while_launch_runs(event_loop: asyncio.AbstractEventLoop, function: Callable[..., T], *args) -> T:
    """Call `function` in a worker thread while launch's event loop runs (as launch_pytest runs tests).

    For fixtures that talk to launched nodes: launch starts the processes in that loop, after the
    launch fixture has returned, and reads their output there.
    """
    return event_loop.run_until_complete(event_loop.run_in_executor(None, functools.partial(function, *args)))


def launched_tracker(launch: LaunchFixture,
                     event_loop: asyncio.AbstractEventLoop) -> Iterator[LaunchedTracker]:
    """Yield a client of the launch fixture's tracker_node and close it after (a module fixture's body)."""
    node = while_launch_runs(event_loop, LaunchedTracker, launch[1])
    yield node
    node.close()
