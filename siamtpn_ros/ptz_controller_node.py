"""ptz_controller_node: turns tracker detections into pan/tilt/zoom velocity commands (in progress)."""
import sys
from typing import List, Optional


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of `ros2 run siamtpn_ros ptz_controller_node`."""
    argv = sys.argv if args is None else args
    if '--help' in argv or '-h' in argv:
        print('usage: ptz_controller_node --ros-args --params-file ptz.yaml '
              '-r detection:=/tracker_node/detection')
        return 0
    print('ptz_controller_node: not implemented yet', file=sys.stderr)
    return 1


if __name__ == '__main__':
    sys.exit(main())
