"""Starting the package's nodes from tools and scripts: isolated DDS settings, executables, shutdown."""
import os
import pathlib
import signal
import subprocess
import sys
from typing import Dict, List, Optional

PACKAGE = 'siamtpn_ros'


def _install_prefix() -> pathlib.Path:
    try:
        from ament_index_python.packages import get_package_prefix
        return pathlib.Path(get_package_prefix(PACKAGE))
    except (ImportError, LookupError, OSError):
        return pathlib.Path(sys.prefix)  # a pip/venv install: the package lives in this prefix


def share_directory() -> pathlib.Path:
    """share/siamtpn_ros of the installed package (the source tree's files when run from a checkout)."""
    installed = _install_prefix() / 'share' / PACKAGE
    if installed.is_dir():
        return installed
    return pathlib.Path(__file__).resolve().parent.parent


def executable(name: str) -> pathlib.Path:
    """lib/siamtpn_ros/<name>, what `ros2 run siamtpn_ros <name>` starts."""
    return _install_prefix() / 'lib' / PACKAGE / name


def isolated_ros_environment(domain_id: Optional[int] = None) -> Dict[str, str]:
    """Keep DDS on this machine's loopback, on its own domain, with the large-image Fast DDS profile.

    Applied to this process as well (so in-process rclpy uses the same settings); returns the
    environment for child processes.
    """
    default = 100 + os.getpid() % 100
    domain = domain_id if domain_id is not None else int(os.environ.get('ROS_DOMAIN_ID', default))
    settings = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_DOMAIN_ID': str(domain),
                'FASTRTPS_DEFAULT_PROFILES_FILE': str(share_directory() / 'config' / 'fastdds_profile.xml')}
    os.environ.update(settings)
    return dict(os.environ)


def start_node(name: str, parameters: Dict[str, object], remaps: Optional[List[str]] = None,
               env: Optional[Dict[str, str]] = None, log_path: Optional[str] = None) -> subprocess.Popen:
    """Start an installed node in its own process, as `ros2 run` would; output to `log_path` if given."""
    args = [str(executable(name)), '--ros-args']
    for key, value in parameters.items():
        args += ['-p', f'{key}:={value}']
    for remap in remaps or []:
        args += ['-r', remap]
    output = open(log_path, 'w') if log_path else subprocess.DEVNULL
    return subprocess.Popen(args, env=env or dict(os.environ), stdout=output, stderr=subprocess.STDOUT)


def stop_node(process: subprocess.Popen, timeout: float = 20.0) -> int:
    """Interrupt a node as Ctrl-C does and wait for it; kill it if it does not exit. Returns its code."""
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
    try:
        return process.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        return process.wait()
