"""The start-up and shutdown every node executable shares."""
from typing import Callable, List

import rclpy
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node


def run_node(name: str, argv: List[str], make_node: Callable[[], Node],
             make_executor: Callable[[], Executor] = SingleThreadedExecutor) -> int:
    """Init rclpy, build the node (a ValueError is fatal: exit code 1), spin until Ctrl-C, shut down."""
    rclpy.init(args=argv)
    try:
        node = make_node()
    except ValueError as exc:
        rclpy.logging.get_logger(name).fatal(str(exc))
        rclpy.try_shutdown()
        return 1
    executor = make_executor()
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
