"""A separate process that echoes Detection2D and Image messages back (for the DDS round-trip test).

It runs through the package's own `run_node`, as the product's nodes do: rclpy's default signal
handling can shut the context down while a message is being taken, and the take then raises.
"""
import sys

from rclpy.node import Node
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection2D

from siamtpn_ros.common.node_runner import run_node


class EchoNode(Node):
    """Echo `ping/detection` to `pong/detection` and `ping/image` to `pong/image`."""

    def __init__(self) -> None:
        super().__init__('echo_node')
        det_pub = self.create_publisher(Detection2D, 'pong/detection', 10)
        img_pub = self.create_publisher(Image, 'pong/image', 10)
        self.create_subscription(Detection2D, 'ping/detection', det_pub.publish, 10)
        self.create_subscription(Image, 'ping/image', img_pub.publish, 10)


if __name__ == '__main__':
    sys.exit(run_node('echo_node', sys.argv, EchoNode))
