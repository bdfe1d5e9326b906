"""ptz_sim_node: a virtual PTZ camera over a procedural world, driven by velocity commands.

Publishes `camera/image_raw` (rgb8), `camera/camera_info` (fx grows with zoom), `joint_states` (pan,
tilt, zoom positions and rates) and `groundtruth` (vision_msgs/Detection2D: the target's true box,
same header as the image; no results while less than half of it is in view, zero size when none
is) once per frame. Subscribes `cmd`
(sensor_msgs/JointState velocities, as ptz_controller_node publishes). Simulated time advances by
exactly 1/rate_hz per frame, so a seed gives the same world and trajectories on every run.
`events` scripts occlusions, exits and head slews in the procedural world, e.g.
`occlusion@8+2,exit@14+3,slew@20+0.6:1.5` (kind@start+duration[:value], seconds; see ptz_scene).
`target_speed` and `target_sweep_deg` set how fast the target moves and how far at most it strays
left or right of its home direction (the default takes it out of a still head's 60-degree view).

With `sequence` set (a folder of frames with groundtruth.txt, or a bag with /camera/image_raw and
optionally /groundtruth) the camera is a digital PTZ over that recording instead (see video_world):
a window into each frame, published at width x height, frame i shown at i / sequence_fps seconds,
held or looped at the end (`sequence_end`); with `wait_for_command` the recording stays on its first
frame until the first command arrives or `~/play` (std_srvs/Trigger) is called, so the operator picks
the target before the target moves.
"""
import math
import sys
from typing import List, Optional

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_srvs.srv import Trigger
from vision_msgs.msg import Detection2D, ObjectHypothesisWithPose

from ..common.node_runner import run_node
from .ptz_scene import (CameraModel, HeadLimits, HeadState, parse_events, PtzWorld,
                        scripted_pan_rate, TARGET_SWEEP_DEG)
from .video_sources import open_source
from .video_world import END_RULES, VideoWorld

DEFAULTS = {
    'seed': 0, 'rate_hz': 15.0, 'width': 640, 'height': 360, 'hfov_deg': 60.0,
    'target_speed': 1.0, 'target_size_deg': 5.0, 'target_sweep_deg': TARGET_SWEEP_DEG, 'distractors': 2,
    'max_pan_rate': 1.5, 'max_tilt_rate': 1.0, 'max_zoom_rate': 0.8, 'zoom_max': 4.0, 'lag_s': 0.08,
    'start_offset_deg': 0.0, 'frame_id': 'camera_optical_frame', 'reliable': True,
    'pan_joint': 'pan_joint', 'tilt_joint': 'tilt_joint', 'zoom_joint': 'zoom_joint',
    'sequence': '', 'sequence_fps': 10.0, 'window_fraction': 0.5, 'sequence_end': 'hold',
    'wait_for_command': True, 'events': '',
}


def check(values: dict) -> List[str]:
    """Every reason the parameter values are unusable."""
    out = []
    if not values['rate_hz'] > 0:
        out.append('rate_hz must be > 0')
    if values['width'] < 64 or values['height'] < 64 or values['width'] % 2:
        out.append('width and height must be >= 64 (width even)')
    if not 1 < values['hfov_deg'] < 170:
        out.append('hfov_deg must be in (1, 170)')
    for name in ('target_speed', 'target_size_deg', 'target_sweep_deg', 'max_pan_rate', 'max_tilt_rate',
                 'max_zoom_rate'):
        if not values[name] > 0:
            out.append(f'{name} must be > 0')
    if values['zoom_max'] < 1 or values['lag_s'] < 0 or values['distractors'] < 0:
        out.append('zoom_max must be >= 1, lag_s and distractors >= 0')
    if not values['sequence_fps'] > 0 or not 0 < values['window_fraction'] <= 1:
        out.append('sequence_fps must be > 0 and window_fraction in (0, 1]')
    if values['sequence_end'] not in END_RULES:
        out.append(f'sequence_end must be one of {", ".join(END_RULES)}')
    try:
        parse_events(values['events'])
    except ValueError as exc:
        out.append(str(exc))
    return out


class PtzSimNode(Node):
    """Renders the virtual camera at a fixed rate and follows velocity commands."""

    def __init__(self) -> None:
        super().__init__('ptz_sim_node')
        for name, default in DEFAULTS.items():
            self.declare_parameter(name, default, ParameterDescriptor(read_only=True))
        v = {name: self.get_parameter(name).value for name in DEFAULTS}
        reasons = check(v)
        if reasons:
            raise ValueError('invalid parameters: ' + '; '.join(reasons))
        self.values = v
        self.camera = CameraModel(v['width'], v['height'], v['hfov_deg'])
        self.events = parse_events(v['events'])  # scripted occlusions, exits and slews
        if v['sequence']:
            self.world = VideoWorld(open_source(v['sequence']), self.camera, v['sequence_fps'],
                                    v['window_fraction'], v['sequence_end'])
        else:
            self.world = PtzWorld(v['seed'], self.camera, v['target_speed'], v['target_size_deg'],
                                  v['distractors'], events=self.events,
                                  target_sweep_deg=v['target_sweep_deg'])
        azimuth, elevation, _ = self.world.target_direction(0.0)
        start = HeadState(pan=azimuth + math.radians(v['start_offset_deg']), tilt=-elevation)
        limits = HeadLimits(max_pan_rate=v['max_pan_rate'], max_tilt_rate=v['max_tilt_rate'],
                            max_zoom_rate=v['max_zoom_rate'], zoom_range=(1.0, v['zoom_max']),
                            lag_s=v['lag_s'])
        self.head = self.world.make_head(limits, start)
        self.frame_index = 0
        # The frame from which world time runs (None: a recording waiting for the first command).
        self.playing_from = None if v['sequence'] and v['wait_for_command'] else 0
        self.announced_end = False
        qos = 10 if v['reliable'] else qos_profile_sensor_data
        self.image_pub = self.create_publisher(Image, 'camera/image_raw', qos)
        self.info_pub = self.create_publisher(CameraInfo, 'camera/camera_info', 10)
        self.joint_pub = self.create_publisher(JointState, 'joint_states', 10)
        # Reliable with a deep history: an evaluator that lags a few seconds behind still gets every
        # frame's truth (with 10, a subscriber stalled for 0.7 s at 15 Hz lost frames).
        self.truth_pub = self.create_publisher(Detection2D, 'groundtruth', 100)
        # Only the newest velocity command counts: with a deeper queue a simulator busy rendering (one
        # message per subscription between frames) worked through a second of stale commands after a stop.
        self.create_subscription(JointState, 'cmd', self._on_command, 1)
        self.create_service(Trigger, '~/play', self._on_play)
        self.create_timer(1.0 / v['rate_hz'], self._step)
        self.get_logger().info(f'simulating {v["width"]}x{v["height"]} at {v["rate_hz"]} Hz, '
                               + (self._describe_video() if v['sequence'] else f'seed {v["seed"]}'))

    def _describe_video(self) -> str:
        world, v = self.world, self.values
        width, height = world.source.frame_size
        text = (f'a window into {v["sequence"]} ({len(world)} frames of {width}x{height} at '
                f'{v["sequence_fps"]} fps, {v["sequence_end"]} at the end; window {v["window_fraction"]} '
                'of the width at zoom 1)')
        waiting = '; on its first frame until the first command or ~/play'
        return text + (waiting if self.playing_from is None else '')

    def _on_play(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Start the recording now (a no-op when it plays already or there is none)."""
        response.success = bool(self.values['sequence'])
        if not response.success:
            response.message = 'no recording: the procedural world always runs'
        elif self.playing_from is None:
            self.playing_from = self.frame_index
            response.message = f'playing from camera frame {self.frame_index}'
        else:
            response.message = 'already playing'
        return response

    def _on_command(self, msg: JointState) -> None:
        names = [self.values[k] for k in ('pan_joint', 'tilt_joint', 'zoom_joint')]
        velocity = list(msg.velocity)
        if msg.name and all(n in msg.name for n in names) and len(velocity) == len(msg.name):
            rates = [velocity[msg.name.index(n)] for n in names]
        elif len(velocity) == 3:
            rates = velocity
        else:
            self.get_logger().warning('cmd ignored: expected velocities for pan, tilt and zoom',
                                      throttle_duration_sec=2.0)
            return
        self.head.set_command(*rates)
        if self.playing_from is None:
            self.playing_from = self.frame_index

    def _step(self) -> None:
        dt = 1.0 / self.values['rate_hz']
        sim_time = 0.0 if self.playing_from is None else (self.frame_index - self.playing_from) * dt
        slew = scripted_pan_rate(self.events, sim_time)
        if slew is not None:
            self.head.set_command(slew, 0.0, 0.0)  # a scripted slew overrides the controller
        self.head.step(dt)
        rendered = self.world.render(self.head.state, sim_time)
        if not self.announced_end and self.world.ended(sim_time):
            self.announced_end = True
            self.get_logger().info('the recording has ended: holding its last frame')
        stamp = self.get_clock().now().to_msg()
        image = Image(height=self.camera.height, width=self.camera.width, encoding='rgb8',
                      step=self.camera.width * 3, data=rendered.image.tobytes())
        image.header.stamp, image.header.frame_id = stamp, self.values['frame_id']
        self.image_pub.publish(image)
        self.info_pub.publish(self._camera_info(image.header))
        self.joint_pub.publish(self._joint_state(image.header))
        self.truth_pub.publish(self._groundtruth(image.header, rendered))
        self.frame_index += 1

    def _camera_info(self, header) -> CameraInfo:
        fx, fy, cx, cy = self.camera.intrinsics(self.head.state.zoom)
        info = CameraInfo(header=header, width=self.camera.width, height=self.camera.height,
                          distortion_model='plumb_bob', d=[0.0] * 5)
        info.k = [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0]
        info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        info.p = [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0]
        return info

    def _joint_state(self, header) -> JointState:
        s = self.head.state
        names = [self.values[k] for k in ('pan_joint', 'tilt_joint', 'zoom_joint')]
        return JointState(header=header, name=names,
                          position=[float(s.pan), float(s.tilt), float(s.zoom)],
                          velocity=[float(s.pan_rate), float(s.tilt_rate), float(s.zoom_rate)])

    def _groundtruth(self, header, rendered) -> Detection2D:
        x, y, w, h = rendered.box_xywh
        msg = Detection2D(header=header, id='target')
        msg.bbox.center.position.x, msg.bbox.center.position.y = float(x + w / 2), float(y + h / 2)
        msg.bbox.size_x, msg.bbox.size_y = float(w), float(h)
        if rendered.visible:
            hypothesis = ObjectHypothesisWithPose()
            hypothesis.hypothesis.class_id, hypothesis.hypothesis.score = 'target', 1.0
            msg.results.append(hypothesis)
        return msg


def main(args: Optional[List[str]] = None) -> int:
    """Entry point of `ros2 run siamtpn_ros ptz_sim_node`."""
    argv = sys.argv if args is None else args
    if '--help' in argv or '-h' in argv:
        print('usage: ptz_sim_node --ros-args [-p seed:=7] [-p target_speed:=1.0] '
              '[-p sequence:=DIR_OR_BAG -p rate_hz:=10.0] [-r cmd:=/ptz_controller_node/cmd]')
        print(__doc__)
        print('parameters: ' + ', '.join(DEFAULTS))
        return 0
    return run_node('ptz_sim_node', argv, PtzSimNode)


if __name__ == '__main__':
    sys.exit(main())
