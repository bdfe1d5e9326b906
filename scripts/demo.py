"""The main job, end to end, on an embedded default.

The PTZ simulator is the camera, tracker_node runs the shipped default model, ptz_controller_node steers
the simulated head; the operator sets the target through the parameter service. Everything is recorded
to a bag, and the run leaves an annotated video, a plot and a summary.

    scripts/demo.sh [--duration 30] [--output output/demo] [--weights CKPT | --model fast] [--pick-timeout 60]
    scripts/demo.sh --bag PATH [--box X Y W H]      # replay your own bag through the nodes instead
    scripts/demo.sh --sequence DIR_OR_BAG [--fps 10]  # the digital PTZ over a real recording instead
    scripts/demo.sh --console [--duration 300]       # with the operator console: pick targets in a browser

With --sequence the camera is a window into each frame of a recording (a folder of frames with
groundtruth.txt, or a bag with /camera/image_raw and optionally /groundtruth) that pans, tilts and
zooms as the head is commanded; the recording waits on its first frame while the operator picks the
target, then plays once (at most --duration seconds of it).
"""
import argparse
import json
import os
import shutil
import sys
import time
from typing import Dict, List, Optional

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import String
from tqdm import tqdm
from vision_msgs.msg import Detection2D

from siamtpn_core.checkpoint import SHIPPED_MODELS, shipped_model
from siamtpn_ros.bags.bag_io import BagWriter, detection_box, read_messages
from siamtpn_ros.common.client_node import ClientNode, stop_on_ctrl_c
from siamtpn_ros.common.launching import isolated_ros_environment, start_node, stop_node
from siamtpn_ros.bags.run_analysis import load_run, plot_run, summarize, write_video
from siamtpn_ros.bags import bag_replay, evaluate
from siamtpn_ros.ptz.operator_pick import pick_target, PickError
from siamtpn_ros.ptz.ptz_scene import CameraModel
from siamtpn_ros.ptz.sequence_loop import sim_parameters, start_playback
from siamtpn_ros.ptz.video_sources import open_source
from siamtpn_ros.ptz.video_world import VideoWorld

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
RECORDED = {'/camera/image_raw': (Image, 'sensor_msgs/msg/Image'),
            '/camera/camera_info': (CameraInfo, 'sensor_msgs/msg/CameraInfo'),
            '/groundtruth': (Detection2D, 'vision_msgs/msg/Detection2D'),
            '/joint_states': (JointState, 'sensor_msgs/msg/JointState'),
            '/tracker_node/detection': (Detection2D, 'vision_msgs/msg/Detection2D'),
            '/tracker_node/timing': (DiagnosticArray, 'diagnostic_msgs/msg/DiagnosticArray'),
            '/ptz_controller_node/cmd': (JointState, 'sensor_msgs/msg/JointState')}
SIM_RATE_HZ = 15.0
FRAME_SIZE = (640, 360)  # ptz_sim_node's default width and height
# The nodes wired as launch/ptz_sim.launch.py wires them: the tracker sees the head's motion and the
# camera's focal length, the controller holds the head whenever the tracker is not sure.
TRACKER_REMAPS = ['image:=/camera/image_raw', 'camera_info:=/camera/camera_info']
CONTROLLER_REMAPS = ['detection:=/tracker_node/detection', 'camera_info:=/camera/camera_info',
                     'tracker_state:=/tracker_node/state']


def say(stage: str, text: str) -> None:
    print(f'[demo {stage}] {text}', flush=True)


class Operator(ClientNode):
    """Records every topic of the run into a bag and sets the target as an operator would."""

    def __init__(self, writer: BagWriter) -> None:
        super().__init__('demo_operator')
        self.truth: List[Detection2D] = []
        self.timings = 0
        self.detections = 0
        self.tracker_ready = False  # its latched ~/state came: the model is loaded
        for topic, (cls, msgtype) in RECORDED.items():
            callback = self._recorder(writer, topic, msgtype)
            self.node.create_subscription(cls, topic, callback, RELIABLE, raw=True)
        self.node.create_subscription(String, '/tracker_node/state',
                                      lambda _: setattr(self, 'tracker_ready', True), LATCHED)

    def _recorder(self, writer: BagWriter, topic: str, msgtype: str):
        def record(raw: bytes) -> None:
            writer.write_raw(topic, msgtype, raw, time.time_ns())
            if topic == '/groundtruth':
                self.truth.append(deserialize_message(raw, Detection2D))
            elif topic == '/tracker_node/timing':
                self.timings += 1
            elif topic == '/tracker_node/detection':
                self.detections += 1
        return record

    def set_target(self, view_timeout_s: float) -> None:
        """Pick the target by its true box once it is in view, as a person draws it (PickError if not)."""
        pick_target(self, lambda: self.truth[-1] if self.truth else None, lambda: self.detections,
                    lambda text: say('2/5', text), view_timeout_s=view_timeout_s, frame_size=FRAME_SIZE)


def console(args, env: Dict[str, str], logs: str) -> list:
    """Start operator_console on the camera when --console was given; say where to open it."""
    if not args.console:
        return []
    process = start_node('operator_console', {'port': args.console_port}, remaps=['image:=/camera/image_raw'],
                         env=env, log_path=os.path.join(logs, 'console.log'))
    say('1/5', f'operator console: open http://127.0.0.1:{args.console_port}/ in a browser and drag a box on '
        'the picture to pick a target (Escape stops tracking)')
    return [process]


def run_simulation(args, env: Dict[str, str], bag: str) -> None:
    """Run simulator, tracker and controller live, recorded to `bag`."""
    logs = os.path.join(args.output, 'logs')
    os.makedirs(logs, exist_ok=True)
    camera = f'a window into {args.sequence}' if args.sequence else 'the procedural world'
    width, height = FRAME_SIZE
    say('1/5', f'starting ptz_sim_node ({width}x{height} at {args.rate:g} Hz, {camera}), tracker_node '
        '(default model, 1 thread) and ptz_controller_node')
    simulator = sim_parameters(args.sequence, args.fps) if args.sequence else {
        'seed': args.seed, 'rate_hz': SIM_RATE_HZ, 'target_speed': args.speed,
        'start_offset_deg': args.start_offset_deg}
    processes = [
        *console(args, env, logs),
        start_node('tracker_node', {'weights': args.weights, 'threads': 1},
                   remaps=TRACKER_REMAPS, env=env, log_path=os.path.join(logs, 'tracker.log')),
        start_node('ptz_controller_node', {'image_width': FRAME_SIZE[0], 'image_height': FRAME_SIZE[1]},
                   remaps=CONTROLLER_REMAPS, env=env, log_path=os.path.join(logs, 'controller.log')),
    ]
    try:
        with BagWriter(bag, 'mcap') as writer:
            operator = Operator(writer)
            try:
                # The simulated target moves from the simulator's first frame: the camera starts once
                # the tracker has loaded its model, so the target is still in view when the operator looks.
                _wait(operator, processes, lambda: operator.tracker_ready, 120,
                      'tracker_node did not load its model')
                processes.append(start_node('ptz_sim_node', simulator, env=env,
                                            remaps=['cmd:=/ptz_controller_node/cmd'],
                                            log_path=os.path.join(logs, 'sim.log')))
                _operate(operator, processes, args)
            finally:
                operator.close()
    finally:
        say('4/5', 'stopping the nodes (Ctrl-C, as a user would)')
        for process in processes:
            stop_node(process)


def _wait(operator: Operator, processes, condition, timeout_s: float, failure: str) -> None:
    """Spin until `condition()`; RuntimeError with `failure` after `timeout_s` or when a node exits."""
    def done() -> bool:
        return condition() or any(p.poll() is not None for p in processes)
    if not operator.spin_until(done, timeout_s):
        raise RuntimeError(f'{failure} within {timeout_s:.0f} s: see the logs in the output folder')
    if not condition():
        raise RuntimeError(f'{failure}: a node exited, see the logs in the output folder')


def _operate(operator: Operator, processes, args) -> None:
    # A moment after start: the camera streams and the tracker has frames (it answers each on ~/timing).
    _wait(operator, processes, lambda: len(operator.truth) > args.rate and operator.timings > 5, 120,
          'the simulator did not stream to the tracker')
    operator.set_target(args.pick_timeout)
    if args.sequence:
        say('2/5', f'the recording plays: {start_playback(operator)}')
    # The duration counts from the first detection (pick_target returns on it).
    start, frames = len(operator.truth), int(args.duration * args.rate)
    if args.sequence:
        frames = min(frames, args.sequence_frames)
    say('3/5', f'tracking and steering for {frames / args.rate:.0f} s of simulated time ({frames} frames)')
    with tqdm(total=frames, unit='frame', desc='closed loop') as progress:
        while len(operator.truth) - start < frames:
            if any(p.poll() is not None for p in processes):
                raise RuntimeError('a node exited early: see output logs')
            done = len(operator.truth) - start
            operator.spin_until(lambda: len(operator.truth) - start > done, 5)
            progress.update(len(operator.truth) - start - progress.n)


def run_bag(args, env: Dict[str, str], bag: str) -> Optional[str]:
    """Replay a user's bag through tracker_node and ptz_controller_node; returns the OPE table, if any."""
    logs = os.path.join(args.output, 'logs')
    os.makedirs(logs, exist_ok=True)
    truth = (detection_box(msg) for _, _, msg, _ in read_messages(args.bag, ['/groundtruth']))
    if not args.box and not any(truth):
        raise PickError(f'{args.bag} has no /groundtruth box to set the target from: give --box X Y W H')
    say('1/5', f'starting tracker_node (1 thread) and ptz_controller_node for {args.bag}')
    processes = [
        *console(args, env, logs),
        start_node('tracker_node', {'weights': args.weights, 'threads': 1, 'max_frame_age_ms': 0.0},
                   remaps=TRACKER_REMAPS, env=env, log_path=os.path.join(logs, 'tracker.log')),
        start_node('ptz_controller_node', {}, remaps=CONTROLLER_REMAPS, env=env,
                   log_path=os.path.join(logs, 'controller.log')),
    ]
    replay_args = ['--record-images', '--record-commands', '/ptz_controller_node/cmd', args.bag, bag]
    replay_args += ['--init-box', *map(str, args.box)] if args.box else ['--init', 'groundtruth']
    source = '--box' if args.box else 'the ground truth'
    say('2/5', f'replaying (lockstep); the target is set from {source}')
    try:
        bag_replay.replay(bag_replay.build_parser().parse_args(replay_args))
    finally:
        say('4/5', 'stopping the nodes')
        for process in processes:
            stop_node(process)
    return None


def report(args, bag: str) -> Dict[str, float]:
    """Video, plot and summary from the recorded bag."""
    say('5/5', 'writing the annotated video, the plot and the summary from the bag')
    run = load_run(bag)
    summary = summarize(run)
    video = write_video(bag, run, os.path.join(args.output, 'tracking.mp4'), args.rate)
    plot = os.path.join(args.output, 'run.png')
    plot_run(run, plot, 'SiamTPN demo: centring, IoU and PTZ commands')
    if any(t is not None for t in run.truth.values()):
        truth, predicted, stats = evaluate.boxes_from_bag(bag)
        ope = evaluate.report_sequence('run', truth, predicted, stats, os.path.join(args.output, 'ope'))
        summary.update({f'ope_{k}': v for k, v in ope.items() if k in ('auc', 'precision_20')})
    with open(os.path.join(args.output, 'summary.json'), 'w') as handle:
        json.dump({**summary, 'bag': bag, 'video': video, 'plot': plot}, handle, indent=2)
    print('\nsummary')
    for key, value in summary.items():
        print(f'  {key:<22} {value:.3f}' if isinstance(value, float) else f'  {key:<22} {value}')
    for key, value in (('bag', bag), ('video', video), ('plot', plot)):
        print(f'  {key:<22} {value}')
    return summary


def main() -> int:
    """Run the demo."""
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--duration', type=float, default=30.0, help='seconds of simulated time')
    parser.add_argument('--output', default='output/demo')
    parser.add_argument('--weights', default='', help='checkpoint (default: the shipped model --model names)')
    parser.add_argument('--model', default='default', choices=sorted(SHIPPED_MODELS),
                        help='the shipped model without --weights: default (the accurate one) or fast')
    parser.add_argument('--seed', type=int, default=7)
    parser.add_argument('--speed', type=float, default=1.0, help='target speed factor')
    parser.add_argument('--bag', help='replay this bag instead of the simulator')
    parser.add_argument('--box', type=float, nargs=4, metavar=('X', 'Y', 'W', 'H'),
                        help='initial box for --bag')
    parser.add_argument('--sequence', help='the digital PTZ over this recording (frame folder or bag)')
    parser.add_argument('--fps', type=float, default=10.0, help="with --sequence: the recording's frame rate")
    parser.add_argument('--console', action='store_true',
                        help='also start operator_console (a web page to watch and pick targets)')
    parser.add_argument('--console-port', type=int, default=8080, help="the console's port")
    parser.add_argument('--start-offset-deg', type=float, default=4.0,
                        help='procedural world: how far (degrees of pan) the camera starts off the target')
    parser.add_argument('--pick-timeout', type=float, default=60.0,
                        help='seconds the operator waits for the target to come into view before giving up')
    args = parser.parse_args()
    args.rate = args.fps if args.sequence else SIM_RATE_HZ
    if args.sequence:
        try:
            args.sequence_frames = len(VideoWorld(open_source(args.sequence), CameraModel(), args.fps))
        except ValueError as exc:
            print(f'demo: {exc}', file=sys.stderr)
            return 2
    args.weights = args.weights or str(shipped_model(args.model))
    if not os.path.isfile(args.weights):
        print(f'demo: no model at {args.weights}', file=sys.stderr)
        return 2
    env = isolated_ros_environment()

    stop_on_ctrl_c()
    bag = os.path.join(args.output, 'run_bag')
    if os.path.exists(bag):
        shutil.rmtree(bag)
    os.makedirs(args.output, exist_ok=True)
    try:
        if args.bag:
            run_bag(args, env, bag)
        else:
            run_simulation(args, env, bag)
    except (RuntimeError, ValueError) as exc:
        print(f'demo: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('demo: interrupted', file=sys.stderr)
        return 130
    report(args, bag)
    return 0


if __name__ == '__main__':
    sys.exit(main())
