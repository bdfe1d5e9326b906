"""A node that tools and scripts spin on demand: its own context, parameter calls, a clean Ctrl-C."""
import signal
import time
from typing import Callable, Dict, Optional

import rclpy
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import SetParametersResult
from rcl_interfaces.srv import SetParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions


class ClientNode:
    """An rclpy node in a context of its own, spun from the caller's thread by `spin_until`."""

    # Set by the handler `stop_on_ctrl_c` installs; rclpy's waits would swallow a KeyboardInterrupt.
    interrupted = False

    def __init__(self, name: str) -> None:
        self.context = rclpy.Context()
        # No rclpy signal handler: Ctrl-C is ours, so callers can close bags properly.
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Process callbacks until `condition()` holds (True) or `timeout` seconds pass (False).

        Raises KeyboardInterrupt once Ctrl-C was pressed (see `stop_on_ctrl_c`).
        """
        deadline = time.monotonic() + timeout
        while not condition():
            if ClientNode.interrupted:
                raise KeyboardInterrupt
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.executor.spin_once(timeout_sec=min(0.02, remaining))
        return True

    def spin_for(self, seconds: float) -> None:
        """Process callbacks for `seconds`."""
        self.spin_until(lambda: False, seconds)

    def set_parameters(self, node_name: str, values: Dict[str, object],
                       timeout: float = 30.0) -> Optional[SetParametersResult]:
        """Call `/<node_name>/set_parameters`; the first result, or None when there was no answer."""
        client = self.node.create_client(SetParameters, f'/{node_name.strip("/")}/set_parameters')
        try:
            if not self.spin_until(client.service_is_ready, timeout):
                return None
            request = SetParameters.Request(
                parameters=[ParameterMsg(name=k, value=Parameter(k, value=v).get_parameter_value())
                            for k, v in values.items()])
            future = client.call_async(request)
            if not self.spin_until(future.done, timeout):
                return None
            return future.result().results[0]
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        """Destroy the node and shut its context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def stop_on_ctrl_c() -> None:
    """Make Ctrl-C stop every ClientNode at its next spin (as KeyboardInterrupt)."""
    signal.signal(signal.SIGINT, lambda *_: setattr(ClientNode, 'interrupted', True))
