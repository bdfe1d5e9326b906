"""The PTZ loop on a recorded sequence, measured: the digital PTZ camera, controller and a detection source.

The detection source is the ground truth (`oracle`: the controller alone) or tracker_node (`tracker`:
the whole system, its target set from the first frame's true box as an operator would). The
recording waits on its first frame until the first command, then plays once: a run is the
sequence's frames from there.

The recording waits on its first frame until the first command or `/ptz_sim_node/play`: the runner
waits for the controller's first command (it holds detections until the camera's CameraInfo comes)
and calls play after it, or after a bound, since a controller holding for an uncertain tracker might
never command the head.
"""
import math
import os
import time
from typing import Dict, Optional

import numpy as np
from std_srvs.srv import Trigger
from tqdm import tqdm

from ..common.client_node import ClientNode
from ..common.launching import start_node, stop_node
from .closed_loop import (centring_errors, COMMAND_TOPIC, ORACLE_TOPIC, Recorder, Recording, TRACKER_TOPIC,
                          wait_for_wiring, wait_until_alone)
from .ptz_scene import HeadState
from .video_world import WindowGeometry

DETECTORS = ('oracle', 'tracker')
FIRST_COMMAND_WAIT_S = 10.0   # past the controller's own wait for CameraInfo (3.5 s)


def sim_parameters(sequence: str, fps: float, width: int = 640, height: int = 360) -> Dict[str, object]:
    """ptz_sim_node's parameters for a recording: one camera frame per recorded frame."""
    return {'sequence': sequence, 'sequence_fps': fps, 'rate_hz': fps, 'width': width, 'height': height,
            'wait_for_command': True}


def run_sequence_loop(sim: Dict[str, object], frames: int, env: Dict[str, str], log_dir: str,
                      detector: str = 'oracle', controller: Optional[Dict[str, object]] = None,
                      tracker: Optional[Dict[str, object]] = None, progress: bool = True) -> Recording:
    """Run the loop on `sim['sequence']` for `frames` recorded frames; the recording covers only those."""
    if detector not in DETECTORS:
        raise ValueError(f'detector must be one of {", ".join(DETECTORS)}')
    recording = Recording(int(sim.get('width', 640)), int(sim.get('height', 360)))
    os.makedirs(log_dir, exist_ok=True)
    wait_until_alone()
    processes = _start_nodes(sim, detector, controller or {}, tracker or {}, env, log_dir)
    recorder = Recorder(recording, relay=detector == 'oracle')
    try:
        _wait(recorder, processes, lambda: recording.truth and (detector == 'oracle' or recording.timings),
              'the simulator (or the tracker) did not start', 120.0)
        wait_for_wiring(recorder, processes, ORACLE_TOPIC if detector == 'oracle' else TRACKER_TOPIC, 60.0)
        if detector == 'tracker':
            _set_target(recorder)
        # The controller's first command starts the recording itself, once it has the camera's
        # intrinsics; play is for a controller that holds (an uncertain tracker) or never heard them.
        recorder.spin_until(lambda: recording.commands, FIRST_COMMAND_WAIT_S)
        asked = time.time()
        start_playback(recorder)
        start = min([asked] + [c[0] for c in recording.commands[:1]])  # the oracle's first command may lead
        _play(recorder, processes, start, frames, float(sim.get('sequence_fps', 10.0)), progress)
    finally:
        recorder.close()
        for process in processes:
            stop_node(process)
    _trim(recording, start, frames)
    return recording


def _start_nodes(sim, detector: str, controller, tracker, env, log_dir: str) -> list:
    """Start the nodes wired as ptz_sim.launch.py wires them (the oracle stands in for the tracker)."""
    remaps = ['camera_info:=/camera/camera_info']
    if detector == 'oracle':
        remaps.append(f'detection:={ORACLE_TOPIC}')
    else:
        remaps += [f'detection:={TRACKER_TOPIC}', 'tracker_state:=/tracker_node/state']
    processes = [
        start_node('ptz_sim_node', sim, remaps=[f'cmd:={COMMAND_TOPIC}'], env=env,
                   log_path=os.path.join(log_dir, 'ptz_sim_node.log')),
        start_node('ptz_controller_node', controller, remaps=remaps, env=env,
                   log_path=os.path.join(log_dir, 'ptz_controller_node.log'))]
    if detector == 'tracker':
        processes.append(start_node('tracker_node', {'threads': 1, **tracker},
                                    remaps=['image:=/camera/image_raw', 'camera_info:=/camera/camera_info'],
                                    env=env, log_path=os.path.join(log_dir, 'tracker_node.log')))
    return processes


def _wait(recorder: Recorder, processes, condition, failure: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline or any(p.poll() is not None for p in processes):
            raise RuntimeError(f'{failure} (see the logs)')
        recorder.spin_for(0.05)


def start_playback(client: ClientNode, timeout_s: float = 30.0) -> str:
    """Call `/ptz_sim_node/play` (the recording leaves its first frame); returns the answer's message."""
    service = client.node.create_client(Trigger, '/ptz_sim_node/play')
    try:
        if not client.spin_until(service.service_is_ready, timeout_s):
            raise RuntimeError('/ptz_sim_node/play did not answer')
        future = service.call_async(Trigger.Request())
        if not client.spin_until(future.done, timeout_s):
            raise RuntimeError('/ptz_sim_node/play did not answer')
        if not future.result().success:
            raise RuntimeError(f'/ptz_sim_node/play refused: {future.result().message}')
        return future.result().message
    finally:
        client.node.destroy_client(service)


def _set_target(recorder: Recorder) -> None:
    """Set tracker_node's target to the true box on the (held) first frame, as an operator would."""
    visible = [t for t in recorder.recording.truth if t[5]]
    if not visible:
        raise RuntimeError('the target is not in the window on the first frame')
    _, cx, cy, w, h, _ = visible[-1]
    box = [float(round(v)) for v in (cx - w / 2, cy - h / 2, w, h)]
    result = recorder.set_parameters('tracker_node', {'target_box': box}, timeout=60)
    if result is None or not result.successful:
        raise RuntimeError(f'tracker_node refused the target: {result.reason if result else "no answer"}')


def _play(recorder: Recorder, processes, start: float, frames: int, fps: float, progress: bool) -> None:
    def played() -> int:
        return sum(1 for t in recorder.recording.truth if t[0] > start)
    deadline = time.monotonic() + 3 * frames / fps + 30
    with tqdm(total=frames, unit='frame', desc='closed loop', disable=not progress) as bar:
        while played() < frames:
            if time.monotonic() > deadline or any(p.poll() is not None for p in processes):
                raise RuntimeError(f'the run stopped after {played()} of {frames} frames (see the logs)')
            recorder.spin_for(0.1)
            bar.update(min(played(), frames) - bar.n)


def _trim(recording: Recording, start: float, frames: int) -> None:
    """Keep the frames played from `start`, the first `frames` of them, and what happened meanwhile."""
    recording.truth = [t for t in recording.truth if t[0] > start][:frames]
    end = recording.truth[-1][0] if recording.truth else start
    recording.joints = [j for j in recording.joints if start < j[0] <= end]
    recording.commands = [c for c in recording.commands if start <= c[0] <= end]
    recording.detections = [d for d in recording.detections if d[0] <= end]


def sequence_metrics(recording: Recording, geometry: Optional[WindowGeometry] = None) -> Dict[str, float]:
    """Frames, share with the target inside the window, centring error, zoom and the target's size.

    Centring errors are fractions of the window's width and height (RMS of the distance, 95th
    percentile of the larger axis), over the frames with the target inside; `at_edge` is the share of
    frames with the window against an edge of the recorded frame (needs `geometry`).
    """
    frames = len(recording.truth)
    errors = centring_errors(recording)
    zoom = np.asarray([j[3] for j in recording.joints], dtype=np.float64)
    sizes = [max(w / recording.width, h / recording.height) for *_, w, h, seen in recording.truth if seen]
    distance = np.sqrt(np.sum(errors[:, 1:] ** 2, axis=1))
    larger = np.max(np.abs(errors[:, 1:]), axis=1) if len(errors) else np.zeros(0)
    out = {'frames': frames, 'inside': len(errors) / frames if frames else math.nan,
           'rms_centring': float(np.sqrt(np.mean(distance ** 2))) if len(errors) else math.nan,
           'p95_centring': float(np.percentile(larger, 95)) if len(errors) else math.nan,
           'zoom_mean': float(zoom.mean()) if zoom.size else math.nan,
           'zoom_min': float(zoom.min()) if zoom.size else math.nan,
           'zoom_max': float(zoom.max()) if zoom.size else math.nan,
           'size_fraction': float(np.mean(sizes)) if sizes else math.nan}
    if geometry is not None:
        out['at_edge'] = _at_edge_share(recording, geometry)
    return out


def _at_edge_share(recording: Recording, geometry: WindowGeometry) -> float:
    if not recording.joints:
        return math.nan
    touching = [any(geometry.at_edge(HeadState(pan=j[1], tilt=j[2], zoom=j[3]))) for j in recording.joints]
    return float(np.mean(touching))


def plot_sequence_runs(runs: Dict[str, Recording], path: str, title: str = '') -> None:
    """Centring error, zoom and the target's size over time for each detection source, one PNG."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    figure, (error_axis, zoom_axis, size_axis) = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for name, recording in runs.items():
        _plot_one(error_axis, zoom_axis, size_axis, name, recording)
    error_axis.axhspan(0, 5, color='green', alpha=0.08, label='5%')
    error_axis.set_ylabel('centring error (% of window)')
    zoom_axis.set_ylabel('zoom')
    size_axis.set_ylabel('target size (fraction)')
    size_axis.set_xlabel('time (s)')
    for axis in (error_axis, zoom_axis, size_axis):
        axis.grid(True, alpha=0.3)
        axis.legend(loc='upper right', fontsize=8)
    if title:
        error_axis.set_title(title)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def _plot_one(error_axis, zoom_axis, size_axis, name: str, recording: Recording) -> None:
    if not recording.truth:
        return
    start = recording.truth[0][0]
    times = np.asarray([t[0] - start for t in recording.truth])
    errors = np.full(len(times), np.nan)
    sizes = np.full(len(times), np.nan)
    for index, (_, cx, cy, w, h, seen) in enumerate(recording.truth):
        if seen:
            errors[index] = 100 * math.hypot(cx / recording.width - 0.5, cy / recording.height - 0.5)
            sizes[index] = max(w / recording.width, h / recording.height)
    line, = error_axis.plot(times, errors, label=f'{name} ({100 * np.mean(~np.isnan(errors)):.0f}% inside)')
    outside = times[np.isnan(errors)]
    error_axis.plot(outside, np.zeros_like(outside), 'x', color=line.get_color(), markersize=4)
    joints = np.asarray([(j[0] - start, j[3]) for j in recording.joints]).reshape(-1, 2)
    zoom_axis.plot(joints[:, 0], joints[:, 1], color=line.get_color(), label=name)
    size_axis.plot(times, sizes, color=line.get_color(), label=name)


def recorded_frames(source_length: int, seconds: float, fps: float) -> int:
    """Frames a run plays: the whole recording, or `seconds` of it."""
    return max(1, min(source_length, int(round(seconds * fps))))
