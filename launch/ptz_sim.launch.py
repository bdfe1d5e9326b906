"""The closed loop without hardware: ptz_sim_node as the camera, tracker_node, ptz_controller_node.

    ros2 launch siamtpn_ros ptz_sim.launch.py [weights:=CKPT | model:=fast] [seed:=7] [target_speed:=1.0]
    ros2 launch siamtpn_ros ptz_sim.launch.py sequence:=DIR_OR_BAG [sequence_fps:=10.0] [rate_hz:=10.0]
(`sequence`: the digital PTZ over a recording instead of the procedural world; it stays on its first
frame until the head is first commanded.) `bridge:=mavlink|onvif` also sends the commands to a real head.
Then pick the target: ros2 param set /tracker_node target_box "[x, y, w, h]"; or add `console:=true`
and draw it in a browser at http://127.0.0.1:8080/ (operator_console; console_host, console_port,
console_token).
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from siamtpn_ros.bridges.launch_description import bridge_arguments, bridge_nodes

from siamtpn_ros.console.launch_entities import console_entities


def _typed(name: str, kind: type) -> ParameterValue:
    """Return a launch argument as a parameter of a fixed type (`10` stays a double, `123` a path)."""
    return ParameterValue(LaunchConfiguration(name), value_type=kind)


def generate_launch_description() -> LaunchDescription:
    config = os.path.join(get_package_share_directory('siamtpn_ros'), 'config')
    return LaunchDescription([
        DeclareLaunchArgument('weights', default_value='',
                              description='SiamTPN checkpoint; empty: the shipped model `model` names'),
        DeclareLaunchArgument('model', default_value='default',
                              description='the shipped model without weights: default (accurate) or fast'),
        DeclareLaunchArgument('seed', default_value='7'),
        DeclareLaunchArgument('target_speed', default_value='1.0'),
        DeclareLaunchArgument('sequence', default_value='',
                              description='frame folder (img/, groundtruth.txt) or bag; empty: procedural'),
        DeclareLaunchArgument('sequence_fps', default_value='10.0',
                              description="the recording's frame rate"),
        DeclareLaunchArgument('rate_hz', default_value='15.0',
                              description='camera frame rate (a sequence: its fps shows each frame once)'),
        Node(package='siamtpn_ros', executable='ptz_sim_node', name='ptz_sim_node', output='screen',
             parameters=[{'seed': LaunchConfiguration('seed'),
                          'target_speed': LaunchConfiguration('target_speed'),
                          'sequence': _typed('sequence', str), 'sequence_fps': _typed('sequence_fps', float),
                          'rate_hz': _typed('rate_hz', float)}],
             remappings=[('cmd', '/ptz_controller_node/cmd')]),
        Node(package='siamtpn_ros', executable='tracker_node', name='tracker_node', output='screen',
             parameters=[os.path.join(config, 'tracker.yaml'),
                         {'weights': LaunchConfiguration('weights'), 'model': LaunchConfiguration('model')}],
             remappings=[('image', '/camera/image_raw'), ('camera_info', '/camera/camera_info')]),
        Node(package='siamtpn_ros', executable='ptz_controller_node', name='ptz_controller_node',
             output='screen', parameters=[os.path.join(config, 'ptz.yaml')],
             remappings=[('detection', '/tracker_node/detection'), ('tracker_state', '/tracker_node/state'),
                         ('tracker_stop', '/tracker_node/stop'),
                         ('camera_info', '/camera/camera_info')]),
        *bridge_arguments(),
        # A real head mirrors the simulated one (its wiring and signs checked safely); the simulator
        # keeps /joint_states, the head's pose goes to /<bridge>/joint_states.
        *bridge_nodes(config, joint_states=None),
        *console_entities('/camera/image_raw'),
    ])
