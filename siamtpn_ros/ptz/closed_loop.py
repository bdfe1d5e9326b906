"""Running the PTZ loop (simulator, controller and a detection source) and measuring how well it centres.

The detection source is either the SiamTPN tracker_node or a ground-truth "oracle" that republishes
the simulator's true box, so the control loop can be judged apart from the network.
"""
import math
import os
import time
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from vision_msgs.msg import Detection2D

from ..common.client_node import ClientNode
from ..common.messages import seconds_of, timing_values
from ..common.launching import start_node, stop_node

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
ORACLE_TOPIC = '/oracle/detection'
TRACKER_TOPIC = '/tracker_node/detection'
COMMAND_TOPIC = '/ptz_controller_node/cmd'
CAMERA_INFO_TOPIC, JOINTS_TOPIC = '/camera/camera_info', '/joint_states'


def _box(msg: Detection2D) -> Tuple[float, float, float, float]:
    b = msg.bbox
    return b.center.position.x, b.center.position.y, b.size_x, b.size_y


@dataclass
class Recording:
    """What happened in a run, by topic; times in seconds: message stamps, on the wall clock.

    `relays` is (truth stamp, wall time the oracle relayed it): how late the oracle served the loop.
    """

    width: int
    height: int
    truth: List[Tuple[float, float, float, float, float, bool]] = field(default_factory=list)
    detections: List[Tuple[float, float, float, float, float, float]] = field(default_factory=list)
    commands: List[Tuple[float, float, float, float]] = field(default_factory=list)
    joints: List[Tuple[float, ...]] = field(default_factory=list)
    timings: List[Dict[str, str]] = field(default_factory=list)
    relays: List[Tuple[float, float]] = field(default_factory=list)
    detections_stopped_at: Optional[float] = None


class Recorder(ClientNode):
    """An in-process node recording the loop's topics; with `relay`, it is also the ground-truth oracle."""

    def __init__(self, recording: Recording, relay: bool) -> None:
        super().__init__('closed_loop_recorder')
        self.recording = recording
        self.relaying = relay
        self.oracle = self.node.create_publisher(Detection2D, ORACLE_TOPIC, RELIABLE) if relay else None
        n = self.node
        n.create_subscription(Detection2D, '/groundtruth', self._on_truth, RELIABLE)
        detection_topic = ORACLE_TOPIC if relay else TRACKER_TOPIC
        n.create_subscription(Detection2D, detection_topic, self._on_detection, RELIABLE)
        n.create_subscription(JointState, COMMAND_TOPIC, self._on_command, RELIABLE)
        n.create_subscription(JointState, JOINTS_TOPIC, self._on_joints, RELIABLE)
        n.create_subscription(DiagnosticArray, '/tracker_node/timing', self._on_timing, RELIABLE)

    def _on_truth(self, msg: Detection2D) -> None:
        visible, stamp = bool(msg.results), seconds_of(msg.header)
        self.recording.truth.append((stamp, *_box(msg), visible))
        if self.relaying and visible:
            self.oracle.publish(msg)
            self.recording.relays.append((stamp, time.time()))

    def _on_detection(self, msg: Detection2D) -> None:
        score = msg.results[0].hypothesis.score if msg.results else 1.0
        self.recording.detections.append((seconds_of(msg.header), *_box(msg), score))

    def _on_command(self, msg: JointState) -> None:
        stamp = seconds_of(msg.header) or time.time()
        self.recording.commands.append((stamp, *[float(v) for v in msg.velocity]))

    def _on_joints(self, msg: JointState) -> None:
        self.recording.joints.append((seconds_of(msg.header), *msg.position, *msg.velocity))

    def _on_timing(self, msg: DiagnosticArray) -> None:
        values = timing_values(msg)
        values['stamp'] = str(seconds_of(msg.header))
        self.recording.timings.append(values)


LOOP_NODES = ('ptz_sim_node', 'ptz_controller_node')


# Longer than Fast DDS's participant announcement period (3 s): a node whose first announcements the
# probe missed on a loaded machine is announced again within it (1 s missed one in CI with a CPU hog).
DISCOVERY_S = 3.5


def wait_until_alone(names=LOOP_NODES, discovery_s: float = DISCOVERY_S, timeout_s: float = 20.0) -> None:
    """Wait until no node of these names runs on this ROS domain; raise a RuntimeError naming it if one stays.

    A simulator or controller left running (another run, a node still shutting down) would answer
    `/ptz_sim_node/play`, publish its own `/groundtruth` into the recording and steer the head.
    """
    probe = ClientNode('closed_loop_probe')
    try:
        probe.spin_for(discovery_s)  # let discovery report what runs already

        def running() -> List[str]:
            return [name for name in names if name in probe.node.get_node_names()]
        if not probe.spin_until(lambda: not running(), timeout_s):
            raise RuntimeError(f'{", ".join(running())} already running on ROS_DOMAIN_ID '
                               f'{probe.context.get_domain_id()}: '
                               'stop it or run the loop on another domain')
    finally:
        probe.close()


def run_oracle_loop(duration_s: float, sim: Dict[str, object], controller: Dict[str, object],
                    env: Dict[str, str], log_dir: str, stop_detections_after_s: Optional[float] = None,
                    linger_s: float = 0.0) -> Recording:
    """Run simulator, controller and ground-truth oracle for `duration_s` seconds of wall time.

    With `stop_detections_after_s` the oracle goes quiet at that moment (the track is "lost") and the
    run continues for `linger_s` more seconds.
    """
    width, height = int(sim.get('width', 640)), int(sim.get('height', 360))
    recording = Recording(width, height)
    os.makedirs(log_dir, exist_ok=True)
    wait_until_alone()
    processes = [
        start_node('ptz_sim_node', sim, remaps=[f'cmd:={COMMAND_TOPIC}'], env=env,
                   log_path=os.path.join(log_dir, 'ptz_sim_node.log')),
        start_node('ptz_controller_node', controller,
                   remaps=[f'detection:={ORACLE_TOPIC}', f'camera_info:={CAMERA_INFO_TOPIC}'], env=env,
                   log_path=os.path.join(log_dir, 'ptz_controller_node.log')),
    ]
    recorder = Recorder(recording, relay=True)
    try:
        _wait_for_frames(recorder, processes)
        for messages in (recording.truth, recording.commands, recording.joints, recording.relays):
            messages.clear()
        recorder.spin_for(stop_detections_after_s if stop_detections_after_s is not None else duration_s)
        if stop_detections_after_s is not None:
            recorder.relaying = False
            recording.detections_stopped_at = time.time()
            recorder.spin_for(linger_s)
    finally:
        recorder.close()
        for process in processes:
            stop_node(process)
    return recording


def _wait_for_frames(recorder: Recorder, processes, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not recorder.recording.truth:
        if time.monotonic() > deadline or any(p.poll() is not None for p in processes):
            raise RuntimeError('the simulator did not start (see its log)')
        recorder.spin_for(0.1)
    wait_for_wiring(recorder, processes, ORACLE_TOPIC, max(1.0, deadline - time.monotonic()))


def missing_links(recorder: Recorder, detection_topic: str) -> List[str]:
    """Name the links of the loop not in place yet; empty once detections and head poses reach it.

    Detections published before the controller's subscription matched are lost (volatile QoS): a run
    started then has the head standing still at first while every frame looks served.
    """
    def subscribes(node_name: str, topic: str) -> bool:
        return any(info.node_name == node_name
                   for info in recorder.node.get_subscriptions_info_by_topic(topic))
    links = [('ptz_controller_node', topic) for topic in (detection_topic, CAMERA_INFO_TOPIC, JOINTS_TOPIC)]
    missing = [f'{node} subscribed to {topic}' for node, topic in links + [('ptz_sim_node', COMMAND_TOPIC)]
               if not subscribes(node, topic)]
    # The recorder's own detection subscription is one match; the controller's is the second.
    if recorder.oracle is not None and recorder.oracle.get_subscription_count() < 2:
        missing.append(f"the oracle's {detection_topic} publisher matched by ptz_controller_node")
    return missing


def wait_for_wiring(recorder: Recorder, processes, detection_topic: str, timeout_s: float) -> None:
    """Wait until `missing_links` is empty; a RuntimeError naming what is missing when `timeout_s` passes."""
    deadline = time.monotonic() + timeout_s
    while missing := missing_links(recorder, detection_topic):
        if any(p.poll() is not None for p in processes):
            raise RuntimeError('a node of the loop stopped before the loop was wired (see the logs)')
        if time.monotonic() > deadline:
            raise RuntimeError(f'the loop was not wired after {timeout_s:.0f} s, '
                               f'missing: {"; ".join(missing)}')
        recorder.spin_for(0.05)


def centring_errors(recording: Recording) -> np.ndarray:
    """Return (N, 3): time, horizontal and vertical offset of the target from the image centre.

    Time counts from the first frame; offsets are fractions of the image width and height; one row
    per frame with the target visible.
    """
    rows = [(t, (cx - recording.width / 2) / recording.width, (cy - recording.height / 2) / recording.height)
            for t, cx, cy, _, _, visible in recording.truth if visible]
    out = np.asarray(rows, dtype=np.float64).reshape(-1, 3)
    if len(out):
        out[:, 0] -= recording.truth[0][0]
    return out


def served_in_time(recording: Recording, times: np.ndarray, late_s: float, before_s: float = 0.2,
                   after_s: float = 1.0) -> np.ndarray:
    """Mask of `times` (s from the first frame) away from the moments the loop was not served in time.

    Not served: more than `late_s` between two controller commands or between two of the simulator's
    frames, or an oracle relay more than `late_s` after its frame's stamp. On a loaded machine a
    starved process leaves the target uncorrected for a moment, and a starved simulator's world runs
    slower than the wall clock the controller reckons with; neither says anything of the control law.
    Frames from `before_s` before such a stall to `after_s` after it are left out.
    """
    stalls = []
    for stamps in ([c[0] for c in recording.commands], [t[0] for t in recording.truth]):
        stalls += [(previous, t) for previous, t in zip(stamps, stamps[1:]) if t - previous > late_s]
    stalls += [(stamp, relayed) for stamp, relayed in recording.relays if relayed - stamp > late_s]
    spans = np.asarray(stalls, dtype=np.float64).reshape(-1, 2) - recording.truth[0][0]
    times = np.asarray(times, dtype=np.float64)[:, None]
    near = (times > spans[:, 0] - before_s) & (times < spans[:, 1] + after_s)
    return ~np.any(near, axis=1)


def centring_metrics(recording: Recording, tolerance: float = 0.05) -> Dict[str, float]:
    """Settling time (after which the error stays within `tolerance`), RMS and max error after it."""
    errors = centring_errors(recording)
    if not len(errors):
        return {'frames': 0, 'settling_s': math.nan, 'rms_after_settling': math.nan,
                'max_after_settling': math.nan}
    radial = np.max(np.abs(errors[:, 1:]), axis=1)
    outside = np.flatnonzero(radial > tolerance)
    settle_index = 0 if not len(outside) else outside[-1] + 1
    settled = errors[settle_index:]
    rms = float(np.sqrt(np.mean(np.sum(settled[:, 1:] ** 2, axis=1)))) if len(settled) else math.nan
    return {'frames': int(len(errors)),
            'settling_s': float(errors[settle_index, 0]) if settle_index < len(errors) else math.nan,
            'rms_after_settling': rms,
            'max_after_settling': float(radial[settle_index:].max()) if len(settled) else math.nan,
            'rms_overall': float(np.sqrt(np.mean(np.sum(errors[:, 1:] ** 2, axis=1))))}


def plot_closed_loop(recording: Recording, path: str, title: str = '') -> None:
    """Centring error and commands over time, one PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    errors = centring_errors(recording)
    start = recording.truth[0][0] if recording.truth else 0.0
    commands = np.asarray(recording.commands, dtype=np.float64).reshape(-1, 4)
    figure, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    top.plot(errors[:, 0], 100 * errors[:, 1], label='horizontal (% of width)')
    top.plot(errors[:, 0], 100 * errors[:, 2], label='vertical (% of height)')
    top.axhspan(-5, 5, color='green', alpha=0.08, label='±5%')
    top.set_ylabel('centring error (%)')
    top.legend(loc='upper right')
    top.grid(True, alpha=0.3)
    if len(commands):
        t = commands[:, 0] - start
        for column, name in ((1, 'pan rad/s'), (2, 'tilt rad/s'), (3, 'zoom 1/s')):
            bottom.plot(t, commands[:, column], label=name)
    if recording.detections_stopped_at is not None:
        for axis in (top, bottom):
            axis.axvline(recording.detections_stopped_at - start, color='k', linestyle='--', linewidth=1)
    bottom.set_xlabel('time (s)')
    bottom.set_ylabel('command')
    bottom.legend(loc='upper right')
    bottom.grid(True, alpha=0.3)
    if title:
        top.set_title(title)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
