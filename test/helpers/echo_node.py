"""A separate process that echoes Detection2D and Image messages back (for the DDS round-trip test)."""
import rclpy
from rclpy.executors import ExternalShutdownException
from sensor_msgs.msg import Image
from vision_msgs.msg import Detection2D


def main() -> None:
    """Echo `ping/detection` to `pong/detection` and `ping/image` to `pong/image` until shut down."""
    rclpy.init()
    node = rclpy.create_node('echo_node')
    det_pub = node.create_publisher(Detection2D, 'pong/detection', 10)
    img_pub = node.create_publisher(Image, 'pong/image', 10)
    node.create_subscription(Detection2D, 'ping/detection', det_pub.publish, 10)
    node.create_subscription(Image, 'ping/image', img_pub.publish, 10)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
