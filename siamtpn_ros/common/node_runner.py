"""The start-up and shutdown every node executable shares.

rclpy's own SIGTERM handling races: its signal thread wakes the executor before it shuts the context
down, so a spin that wakes in between sees a live context, waits again with no timeout, and nothing
ever wakes it (the node ignores SIGTERM until a message happens to arrive). Nodes therefore take
SIGINT and SIGTERM themselves: the signal sets an event, the executor spins in short steps that
check it, and shutdown runs with a deadline.

A teardown call that hangs holding the GIL (seen once in CI: rcl_node_fini under Fast DDS, every other
thread idle) stops Python threads too, the deadline's among them; a POSIX timer then ends the process
from a thread of its own, outside Python, after faulthandler has printed every thread's stack.

Once rclpy has shut down, the process ends at once (`_exit_now`): what a normal interpreter exit
does after that is tear down thousands of torch, OpenCV and OpenVINO modules and run C++ static
destructors: 0.6-6.8 s on a 2-core Intel Xeon with a training run and a CPU hog beside it, nearly
all of the time from SIGTERM to exit (the rclpy shutdown itself took 10-120 ms; 0.1-0.35 s in all now).
"""
import atexit
import ctypes
import faulthandler
import os
import signal
import sys
import threading
from typing import Callable, List, NoReturn, Optional

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

SPIN_STEP_S = 0.1          # the longest a signal waits to be noticed
SHUTDOWN_DEADLINE_S = 1.5  # callbacks still running after this are abandoned, with exit code 0
# The deadline's timer is a Python thread: a C call that hangs holding the GIL would stop it too.
# faulthandler's watchdog is a C thread: it prints every thread's stack at WATCHDOG_S, and a POSIX timer's
# thread calls _exit(0) just after (where no such timer can be armed, faulthandler exits with code 1).
WATCHDOG_S = SHUTDOWN_DEADLINE_S + 1.5
C_EXIT_AFTER_DUMP_S = 0.2


class StopSignal:
    """SIGINT/SIGTERM set an event.

    A repeated signal changes nothing: Ctrl-C under `ros2 launch` reaches a node twice (the terminal
    signals the whole process group, and launch forwards its own), and the shutdown deadline already
    bounds how long the exit takes.
    """

    def __init__(self) -> None:
        self.event = threading.Event()
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._handle)

    def _handle(self, _signum: int, _frame) -> None:
        self.event.set()


def _exit_after_deadline(name: str) -> threading.Timer:
    def give_up() -> None:
        print(f'[{name}] shutdown took over {SHUTDOWN_DEADLINE_S} s: exiting without waiting for it',
              file=sys.stderr, flush=True)
        sys.stdout.flush()
        os._exit(0)
    timer = threading.Timer(SHUTDOWN_DEADLINE_S, give_up)
    timer.daemon = True
    timer.start()
    return timer


class _SigEvent(ctypes.Structure):
    """struct sigevent (Linux, 64 bytes) for SIGEV_THREAD: the function runs in a new thread."""

    _fields_ = [('value', ctypes.c_void_p), ('signo', ctypes.c_int), ('notify', ctypes.c_int),
                ('function', ctypes.c_void_p), ('attributes', ctypes.c_void_p), ('_pad', ctypes.c_byte * 32)]


class _TimeSpec(ctypes.Structure):
    _fields_ = [('sec', ctypes.c_long), ('nsec', ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [('interval', _TimeSpec), ('value', _TimeSpec)]


SIGEV_THREAD, CLOCK_MONOTONIC = 2, 1


def arm_c_exit(seconds: float) -> bool:
    """Arm a one-shot POSIX timer whose thread calls libc's _exit(0): it needs no GIL and no Python.

    Returns False where it cannot be armed (not Linux, no timer_create). The sigval passed to the
    function is 0, _exit's status.
    """
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        exit_address = ctypes.cast(libc._exit, ctypes.c_void_p).value
        event = _SigEvent(value=None, notify=SIGEV_THREAD, function=exit_address)
        timer = ctypes.c_void_p()
        if libc.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
            return False
        whole = int(seconds)
        spec = _ITimerSpec(value=_TimeSpec(whole, int((seconds - whole) * 1e9)))
        return libc.timer_settime(timer, 0, ctypes.byref(spec), None) == 0
    except (AttributeError, OSError):
        return False


def _arm_watchdog() -> None:
    """Print every thread's stack at WATCHDOG_S and end the process with code 0 just after."""
    exits = arm_c_exit(WATCHDOG_S + C_EXIT_AFTER_DUMP_S)
    faulthandler.dump_traceback_later(WATCHDOG_S, exit=not exits)


def _exit_now(code: int) -> NoReturn:
    """End the process after a clean shutdown: atexit handlers run and output is flushed, no teardown."""
    atexit._run_exitfuncs()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def run_node(name: str, argv: List[str], make_node: Callable[[], Node],
             make_executor: Callable[[], Executor] = SingleThreadedExecutor) -> int:
    """Init rclpy, build the node (a ValueError is fatal: exit code 1), spin until a signal, shut down.

    Once spinning ends, the process ends inside this function with exit code 0 (see `_exit_now`).
    """
    stop = StopSignal()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = make_node()
    except ValueError as exc:
        rclpy.logging.get_logger(name).fatal(str(exc))
        rclpy.try_shutdown()
        return 1
    executor = make_executor()
    executor.add_node(node)
    try:
        while not stop.event.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=SPIN_STEP_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        _exit_after_deadline(name)
        _arm_watchdog()
        executor.shutdown(timeout_sec=SHUTDOWN_DEADLINE_S)
        node.destroy_node()
        rclpy.try_shutdown()  # also ends rclpy's logging (its log files are flushed)
    _exit_now(0)


def node_main(name: str, usage: str, make_node: Callable[[], Node], args: Optional[List[str]] = None) -> int:
    """Run a node executable's entry point: print `usage` for --help/-h, else `run_node`."""
    argv = sys.argv if args is None else args
    if '--help' in argv or '-h' in argv:
        print(usage)
        return 0
    return run_node(name, argv, make_node)
