"""ament_python package siamtpn_ros: the SiamTPN tracker core and its ROS 2 nodes."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'siamtpn_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['siamtpn_core', 'siamtpn_core.*', 'siamtpn_ros', 'siamtpn_ros.*']),
    package_data={'siamtpn_core': ['data/*.pt', 'data/*.json', 'kernels/*.c', 'kernels/*.h'],
                  'siamtpn_ros.console': ['static/*.html', 'static/*.js', 'static/*.css']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/launch', glob('launch/*.launch.py')),
        (f'share/{PACKAGE}/config', glob('config/*.yaml') + glob('config/*.xml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='siamtpn_ros developers',
    maintainer_email='siamtpn_ros@example.com',
    description='SiamTPN visual tracker and PTZ controller as ROS 2 nodes',
    license='Apache-2.0',
    tests_require=['pytest'],
    # setuptools >= 72 ignores tests_require; colcon test then finds pytest through the test extra
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'tracker_node = siamtpn_ros.tracking.tracker_node:main',
            'ptz_controller_node = siamtpn_ros.ptz.ptz_controller_node:main',
            'ptz_sim_node = siamtpn_ros.ptz.ptz_sim_node:main',
            'mavlink_gimbal_bridge = siamtpn_ros.bridges.mavlink_gimbal_bridge:main',
            'onvif_ptz_bridge = siamtpn_ros.bridges.onvif_ptz_bridge:main',
            'operator_console = siamtpn_ros.console.operator_console:main',
            'track_sequence = siamtpn_core.cli.track_sequence:main',
            'train = siamtpn_core.cli.train:main',
            'seq2bag = siamtpn_ros.bags.seq2bag:main',
            'bag_replay = siamtpn_ros.bags.bag_replay:main',
            'evaluate = siamtpn_ros.bags.evaluate:main',
            'compare_trackers = siamtpn_core.cli.compare_trackers:main',
            'build_training_data = siamtpn_core.cli.build_training_data:main',
            'pseudo_label_clips = siamtpn_core.cli.pseudo_label_clips:main',
        ],
    },
)
