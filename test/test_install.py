"""A broken install is caught here: executables, ament index, share files, vision_msgs, DDS."""
import ast
import json
import subprocess
import sys
import time

import pytest

from conftest import EXECUTABLES, ROOT, SHARED, VENV

EXPECTED_EXECUTABLES = ('tracker_node', 'ptz_controller_node', 'ptz_sim_node', 'track_sequence', 'train',
                        'seq2bag',
                        'bag_replay', 'evaluate', 'compare_trackers')


@pytest.mark.parametrize('name', EXPECTED_EXECUTABLES)
def test_executable_is_where_ros2_run_looks_and_runs(name: str) -> None:
    exe = EXECUTABLES / name
    assert exe.is_file(), f'{exe} missing: ros2 run siamtpn_ros {name} would fail'
    result = subprocess.run([str(exe), '--help'], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert 'usage' in result.stdout.lower()


def test_ament_index_marker_and_share_files_installed() -> None:
    assert (VENV / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'siamtpn_ros').is_file()
    share = VENV / 'share' / 'siamtpn_ros'
    assert (share / 'package.xml').read_text() == (ROOT / 'package.xml').read_text()
    for folder, pattern in (('launch', '*.launch.py'), ('config', '*.yaml')):
        sources = sorted(p.name for p in (ROOT / folder).glob(pattern))
        assert sources, f'no {pattern} in {folder}/'
        assert sorted(p.name for p in (share / folder).glob(pattern)) == sources


def test_package_xml_declares_ament_python_format_3() -> None:
    import xml.etree.ElementTree as ET
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.get('format') == '3'
    assert root.find('name').text == 'siamtpn_ros'
    assert root.find('export/build_type').text == 'ament_python'
    runtime = {e.text for e in root.findall('exec_depend')}
    assert {'rclpy', 'sensor_msgs', 'vision_msgs', 'std_srvs', 'diagnostic_msgs'} <= runtime


def test_vision_msgs_type_hashes_match_jazzy() -> None:
    sys.path.insert(0, str(ROOT / 'scripts'))
    from check_vision_msgs_hashes import EXPECTED, built_hashes
    expected = json.loads(EXPECTED.read_text())['hashes']
    assert len(expected) == 16
    assert built_hashes() == expected
    shared_copy = SHARED / 'reference' / 'vision_msgs_type_hashes.json'
    if shared_copy.exists():
        assert json.loads(shared_copy.read_text())['hashes'] == expected


@pytest.mark.parametrize('name, nodes', [('siamtpn.launch.py', {'tracker_node', 'ptz_controller_node'}),
                                         ('ptz_sim.launch.py', {'ptz_sim_node', 'tracker_node',
                                                                'ptz_controller_node'})])
def test_launch_files_start_installed_nodes_with_installed_configs(name, nodes, monkeypatch) -> None:
    """Checked statically, then loaded by the launch package (installed with the ros2 CLI)."""
    launch_file = VENV / 'share' / 'siamtpn_ros' / 'launch' / name
    tree = ast.parse(launch_file.read_text())
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert nodes | {'tracker.yaml', 'ptz.yaml'} <= strings
    assert all((EXECUTABLES / node).is_file() for node in nodes)
    try:  # (the repo's own launch/ folder is a namespace package named `launch`: import a submodule)
        from launch.launch_context import LaunchContext
        from launch.launch_description_sources import PythonLaunchDescriptionSource
    except ImportError:
        pytest.skip('launch package not installed (no PyPI wheel for Jazzy; scripts/setup_env.sh installs it '
                    'from ../shared/vendor/ros2-jazzy): only checked statically')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(VENV))
    description = PythonLaunchDescriptionSource(str(launch_file)).get_launch_description(LaunchContext())
    started = {getattr(e, 'node_executable', None) for e in description.entities}
    assert nodes <= started


def test_detection_and_image_round_trip_between_processes(ros_env: dict) -> None:
    import numpy as np
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    from vision_msgs.msg import Detection2D, ObjectHypothesisWithPose

    echo = subprocess.Popen([sys.executable, str(ROOT / 'test' / 'helpers' / 'echo_node.py')], env=ros_env)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('roundtrip_test', context=context)
    try:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        got = {}
        node.create_subscription(Detection2D, 'pong/detection', lambda m: got.setdefault('det', m), qos)
        node.create_subscription(Image, 'pong/image', lambda m: got.setdefault('img', m), qos)
        det_pub = node.create_publisher(Detection2D, 'ping/detection', qos)
        img_pub = node.create_publisher(Image, 'ping/image', qos)
        det = Detection2D(id='target-7')
        det.header.frame_id = 'camera'
        det.header.stamp.sec = 1234
        det.bbox.center.position.x, det.bbox.center.position.y = 320.5, 240.25
        det.bbox.size_x, det.bbox.size_y = 40.0, 80.0
        hyp = ObjectHypothesisWithPose()
        hyp.hypothesis.class_id, hyp.hypothesis.score = 'person', 0.875
        det.results.append(hyp)
        pixels = np.random.default_rng(1).integers(0, 256, (480, 640, 3), dtype=np.uint8)
        img = Image(height=480, width=640, encoding='bgr8', step=640 * 3, data=pixels.tobytes())
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(node)
        deadline = time.monotonic() + 30
        while len(got) < 2 and time.monotonic() < deadline:
            det_pub.publish(det)
            img_pub.publish(img)
            executor.spin_once(timeout_sec=0.2)
        assert 'det' in got and 'img' in got, f'echo did not answer in 30 s (got {sorted(got)})'
        assert got['det'] == det
        echoed = np.frombuffer(bytes(got['img'].data), np.uint8).reshape(480, 640, 3)
        assert np.array_equal(echoed, pixels) and got['img'].encoding == 'bgr8'
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        echo.terminate()
        echo.wait(timeout=20)


def test_style_flake8_and_pep257_on_whole_tree() -> None:
    targets = [str(ROOT / p) for p in ('siamtpn_core', 'siamtpn_ros', 'test', 'scripts', 'launch',
                                       'setup.py')]
    flake8 = subprocess.run([sys.executable, '-m', 'flake8', '--config', str(ROOT / '.flake8'), *targets],
                            capture_output=True, text=True)
    assert flake8.returncode == 0, flake8.stdout + flake8.stderr
    pep257 = subprocess.run([sys.executable, '-m', 'pydocstyle', '--config', str(ROOT / '.pydocstyle'),
                             *targets], capture_output=True, text=True)
    assert pep257.returncode == 0, pep257.stdout + pep257.stderr
