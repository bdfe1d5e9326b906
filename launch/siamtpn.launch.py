"""Start tracker_node and ptz_controller_node with the installed parameter files; a head bridge on request.

    ros2 launch siamtpn_ros siamtpn.launch.py image:=/camera/image_raw [model:=fast] [bridge:=mavlink ...]
    ONVIF_PASSWORD=... ros2 launch siamtpn_ros siamtpn.launch.py bridge:=onvif camera_host:=H camera_user:=U
    ros2 launch siamtpn_ros siamtpn.launch.py image:=/camera/image_raw [console:=true]
(`bridge`: none, mavlink or onvif; see docs/real_heads.md. `console:=true` adds
operator_console on the same image, http://127.0.0.1:8080/.)
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from siamtpn_ros.bridges.launch_description import bridge_arguments, bridge_nodes

from siamtpn_ros.console.launch_entities import console_entities


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory('siamtpn_ros'), 'config')
    weights = LaunchConfiguration('weights')
    image = LaunchConfiguration('image')
    return LaunchDescription([
        DeclareLaunchArgument('weights', default_value='',
                              description='SiamTPN checkpoint path; empty: the shipped model `model` names'),
        DeclareLaunchArgument('model', default_value='default',
                              description='the shipped model without weights: default (accurate) or fast'),
        DeclareLaunchArgument('image', default_value='/camera/image_raw', description='camera image topic'),
        DeclareLaunchArgument('camera_info', default_value='/camera/camera_info'),
        Node(package='siamtpn_ros', executable='tracker_node', name='tracker_node', output='screen',
             parameters=[os.path.join(config, 'tracker.yaml'),
                         {'weights': weights, 'model': LaunchConfiguration('model')}],
             remappings=[('image', image), ('camera_info', LaunchConfiguration('camera_info'))]),
        Node(package='siamtpn_ros', executable='ptz_controller_node', name='ptz_controller_node',
             output='screen', parameters=[os.path.join(config, 'ptz.yaml')],
             remappings=[('detection', '/tracker_node/detection'), ('tracker_state', '/tracker_node/state'),
                         ('tracker_stop', '/tracker_node/stop'),
                         ('camera_info', LaunchConfiguration('camera_info'))]),
        *bridge_arguments(),
        *bridge_nodes(config),
        *console_entities(image),
    ])
