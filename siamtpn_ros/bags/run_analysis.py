"""What a recorded tracking run shows: a summary, an annotated video and a plot, all read from its bag.

The bag holds the camera images, /groundtruth (when known), the tracker's ~/detection and ~/timing,
and the PTZ commands. Everything here is computed from the bag alone, so the figures can be checked
against it.
"""
import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import cv2
import numpy as np

from siamtpn_core.evaluation.metrics import iou, pair_iou
from .bag_io import detection_box, read_messages, stamp_ns

IMAGE_TOPICS = ('/camera/image_raw', '/camera/image_raw/compressed')
TRACKER = '/tracker_node'
COMMAND_TOPIC = '/ptz_controller_node/cmd'


@dataclass
class RunRecord:
    """The bag's content, indexed by image stamp (ns)."""

    frames: List[int] = field(default_factory=list)
    truth: Dict[int, Optional[Tuple[float, float, float, float]]] = field(default_factory=dict)
    detections: Dict[int, Tuple[Tuple[float, float, float, float], float]] = field(default_factory=dict)
    timings: Dict[int, Dict[str, str]] = field(default_factory=dict)
    commands: List[Tuple[float, float, float, float]] = field(default_factory=list)
    init_stamp: Optional[int] = None
    size: Tuple[int, int] = (0, 0)


def load_run(bag: str) -> RunRecord:
    """Read the topics a run records (images only for their stamps and size)."""
    run = RunRecord()
    wanted = [*IMAGE_TOPICS, '/groundtruth', f'{TRACKER}/detection', f'{TRACKER}/timing', f'{TRACKER}/init',
              COMMAND_TOPIC]
    for topic, time_ns, msg, _ in read_messages(bag, wanted):
        if topic in IMAGE_TOPICS:
            run.frames.append(stamp_ns(msg))
            if not run.size[0] and hasattr(msg, 'width'):
                run.size = (int(msg.width), int(msg.height))
        elif topic == '/groundtruth':
            run.truth[stamp_ns(msg)] = detection_box(msg) if len(msg.results) else None
        elif topic.endswith('/detection'):
            score = float(msg.results[0].hypothesis.score) if len(msg.results) else 1.0
            run.detections[stamp_ns(msg)] = (detection_box(msg), score)
        elif topic.endswith('/timing'):
            run.timings[stamp_ns(msg)] = {kv.key: kv.value for kv in msg.status[0].values}
        elif topic.endswith('/init'):
            run.init_stamp = run.init_stamp or stamp_ns(msg)
        else:
            run.commands.append((time_ns / 1e9, *[float(v) for v in msg.velocity[:3]]))
    return run


def tracked_stamps(run: RunRecord) -> List[int]:
    """Frames after the target was set (the first tracking timing, or the recorded init)."""
    tracking = [s for s, t in run.timings.items() if t.get('state') in ('TRACKING', 'LOST')]
    start = min(tracking) if tracking else math.inf
    if run.init_stamp is not None:
        start = min(start, run.init_stamp + 1)
    return [s for s in run.frames if s >= start]


def summarize(run: RunRecord) -> Dict[str, float]:
    """Frames, tracker FPS, latency p50/p95, dropped and lost frames, switches, IoU and centring error."""
    stamps = tracked_stamps(run)
    timings = [run.timings[s] for s in stamps if s in run.timings]
    step = np.asarray([float(t['total_ms']) for t in timings]) if timings else np.zeros(0)
    latency = np.asarray([float(t['latency_ms']) for t in timings if t.get('latency_ms')])
    dropped = 0
    if timings:
        dropped = int(timings[-1].get('dropped_frames', 0)) - int(timings[0].get('dropped_frames', 0))
    out = {'frames': len(run.frames), 'frames_tracked': len(stamps), 'frames_processed': len(timings),
           'tracker_fps': float(1000.0 / np.median(step)) if step.size else math.nan,
           'latency_p50_ms': float(np.percentile(latency, 50)) if latency.size else math.nan,
           'latency_p95_ms': float(np.percentile(latency, 95)) if latency.size else math.nan,
           'dropped_frames': dropped,
           'frames_lost': sum(1 for t in timings if t.get('state') == 'LOST')}
    out.update(following_off_target(run, stamps))
    with_truth = [s for s in stamps if run.truth.get(s) is not None]
    if with_truth:
        truth = np.asarray([run.truth[s] for s in with_truth])
        predicted = np.asarray([run.detections[s][0] if s in run.detections else (math.nan,) * 4
                                for s in with_truth])
        out['mean_iou'] = float(iou(predicted, truth).mean())
        if all(run.size):   # the size comes with the images: a run without them has no centre
            out['rms_centring_error'] = rms_centring_error(truth, run.size)
    return out


OFF_TARGET_IOU = 0.1


def following_off_target(run: RunRecord, stamps: List[int]) -> Dict[str, int]:
    """Frames the tracker said TRACKING with its box off the true target, and how many times it went there.

    Off the target: IoU below 0.1 with the truth, or the target out of sight. A switch is the start of
    such a span: the head follows something else with full confidence. Empty without ground truth.
    """
    if not any(run.truth.get(s) is not None for s in stamps):
        return {}
    off = []
    for stamp in stamps:
        timing, detection, truth = run.timings.get(stamp), run.detections.get(stamp), run.truth.get(stamp)
        tracking = timing is not None and timing.get('state') == 'TRACKING' and detection is not None
        off.append(tracking and (truth is None or pair_iou(detection[0], truth) < OFF_TARGET_IOU))
    switches = sum(1 for before, now in zip([False] + off, off) if now and not before)
    return {'switches': switches, 'frames_tracking_off_target': int(sum(off))}


def rms_centring_error(boxes: np.ndarray, size: Tuple[int, int]) -> float:
    """RMS distance of box centres from the image centre, as a fraction of the image size per axis."""
    width, height = size
    dx = (boxes[:, 0] + boxes[:, 2] / 2 - width / 2) / width
    dy = (boxes[:, 1] + boxes[:, 3] / 2 - height / 2) / height
    return float(np.sqrt(np.mean(dx ** 2 + dy ** 2)))


def _draw(image: np.ndarray, truth, detection, timing: Optional[Dict[str, str]]) -> np.ndarray:
    canvas = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    if truth is not None:
        x, y, w, h = (int(round(v)) for v in truth)
        cv2.rectangle(canvas, (x, y), (x + w, y + h), (0, 200, 0), 1)
    if detection is not None:
        (x, y, w, h), score = detection
        cv2.rectangle(canvas, (int(x), int(y)), (int(x + w), int(y + h)), (0, 0, 255), 2)
    state = timing.get('state', '') if timing else ''
    score = timing.get('score', '') if timing else ''
    text = f'{state} score {float(score):.2f}' if score not in ('', None) else state
    cv2.putText(canvas, text, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 2, cv2.LINE_AA)
    cv2.putText(canvas, 'tracker (red), ground truth (green)', (8, canvas.shape[0] - 10),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
    cx, cy = canvas.shape[1] // 2, canvas.shape[0] // 2
    cv2.line(canvas, (cx - 8, cy), (cx + 8, cy), (255, 255, 255), 1)
    cv2.line(canvas, (cx, cy - 8), (cx, cy + 8), (255, 255, 255), 1)
    return canvas


def _decode(msg) -> np.ndarray:
    if hasattr(msg, 'encoding'):
        pixels = np.asarray(msg.data, dtype=np.uint8).reshape(msg.height, msg.step)[:, :msg.width * 3]
        pixels = pixels.reshape(msg.height, msg.width, 3)
        return pixels if msg.encoding == 'rgb8' else cv2.cvtColor(pixels, cv2.COLOR_BGR2RGB)
    return cv2.cvtColor(cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def write_video(bag: str, run: RunRecord, path: str, fps: float = 15.0) -> str:
    """Annotated video of the camera images (MP4; a GIF when no MP4 encoder works). Returns its path."""
    writer, gif_frames = None, []
    for _, _, msg, _ in read_messages(bag, IMAGE_TOPICS):
        stamp = stamp_ns(msg)
        canvas = _draw(_decode(msg), run.truth.get(stamp), run.detections.get(stamp), run.timings.get(stamp))
        if writer is None and not gif_frames:
            height, width = canvas.shape[:2]
            writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*'mp4v'), fps, (width, height))
            if not writer.isOpened():
                writer = None
        if writer is not None:
            writer.write(canvas)
        else:
            gif_frames.append(cv2.cvtColor(cv2.resize(canvas, None, fx=0.5, fy=0.5), cv2.COLOR_BGR2RGB))
    if writer is not None:
        writer.release()
        return path
    from PIL import Image
    gif = path.rsplit('.', 1)[0] + '.gif'
    images = [Image.fromarray(f) for f in gif_frames[::2]]
    if images:
        images[0].save(gif, save_all=True, append_images=images[1:], duration=int(2000 / fps), loop=0)
    return gif


def plot_run(run: RunRecord, path: str, title: str = '') -> None:
    """Centring error, IoU against ground truth, and pan/tilt/zoom commands over time."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    stamps = tracked_stamps(run) or run.frames
    t0 = (run.frames[0] if run.frames else 0) / 1e9
    figure, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    width, height = run.size
    visible = [s for s in stamps if run.truth.get(s) is not None]
    if visible and width:
        boxes = np.asarray([run.truth[s] for s in visible])
        t = np.asarray(visible) / 1e9 - t0
        dx = 100 * (boxes[:, 0] + boxes[:, 2] / 2 - width / 2) / width
        dy = 100 * (boxes[:, 1] + boxes[:, 3] / 2 - height / 2) / height
        axes[0].plot(t, dx, label='horizontal (% width)')
        axes[0].plot(t, dy, label='vertical (% height)')
        predicted = np.asarray([run.detections[s][0] if s in run.detections else (math.nan,) * 4
                                for s in visible])
        axes[1].plot(t, iou(predicted, boxes), color='tab:red', label='IoU tracker vs ground truth')
    axes[0].set_ylabel('target offset from centre (%)')
    axes[1].set_ylabel('IoU')
    axes[1].set_ylim(0, 1.02)
    if run.commands:
        commands = np.asarray(run.commands)
        for column, name in ((1, 'pan rad/s'), (2, 'tilt rad/s'), (3, 'zoom 1/s')):
            axes[2].plot(commands[:, 0] - t0, commands[:, column], label=name)
    axes[2].set_ylabel('PTZ command')
    axes[2].set_xlabel('time (s)')
    for axis in axes:
        axis.grid(True, alpha=0.3)
        if axis.lines:
            axis.legend(loc='upper right', fontsize=8)
    if title:
        axes[0].set_title(title)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
