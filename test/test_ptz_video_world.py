"""The digital PTZ camera over recorded video: window geometry, the edge rule, time, and frame sources."""
import math

import numpy as np
import pytest

from conftest import require, SEQUENCES
from siamtpn_core.sequences import SequenceError, write_sequence
from siamtpn_ros.ptz.ptz_control import angular_errors
from siamtpn_ros.ptz.ptz_scene import CameraModel, HeadLimits, HeadState
from siamtpn_ros.ptz.video_sources import BagSource, FolderSource, FrameSource, open_source
from siamtpn_ros.ptz.video_world import VideoWorld, WindowGeometry

FRAME_W, FRAME_H = 1280, 720
CAMERA = CameraModel(640, 360, 60.0)
BOX = (600.0, 330.0, 80.0, 60.0)   # centred at (640, 360): the frame's centre


class StillSource(FrameSource):
    """Frames of one random texture; the box at `boxes[i]`."""

    def __init__(self, boxes, seed: int = 0) -> None:
        self.name, self.frame_size, self.boxes = 'still', (FRAME_W, FRAME_H), list(boxes)
        self.image = np.random.default_rng(seed).integers(0, 256, (FRAME_H, FRAME_W, 3), dtype=np.uint8)

    def __len__(self) -> int:
        return len(self.boxes)

    def frame(self, index: int) -> np.ndarray:
        return self.image

    def box(self, index: int):
        return self.boxes[index]


@pytest.fixture()
def world() -> VideoWorld:
    return VideoWorld(StillSource([BOX] * 5), CAMERA, fps=10.0, window_fraction=0.5)


def _still_head(world: VideoWorld, **state):
    return world.make_head(HeadLimits(lag_s=0.0), HeadState(**state))


def _centre(box):
    return box[0] + box[2] / 2, box[1] + box[3] / 2


def test_zoom_1_window_is_half_the_frame_at_one_output_pixel_per_frame_pixel(world) -> None:
    geometry = world.geometry
    assert geometry.window(HeadState()) == (320.0, 180.0, 640.0, 360.0)
    assert geometry.scale(1.0) == 1.0
    rendered = world.render(HeadState(), 0.0)
    assert rendered.image.shape == (360, 640, 3) and rendered.visible
    np.testing.assert_array_equal(rendered.image, world.source.image[180:540, 320:960])
    assert rendered.box_xywh == pytest.approx((280.0, 150.0, 80.0, 60.0))


def test_a_known_pan_command_moves_the_window_and_the_truth_by_the_expected_pixels(world) -> None:
    head = _still_head(world)
    f = world.geometry.focal_px
    head.set_command(0.2, 0.0, 0.0)           # left, for 0.5 s: 0.1 rad
    for _ in range(5):
        head.step(0.1)
    assert head.state.pan == pytest.approx(0.1)
    shift = f * 0.1                            # frame pixels the window moved left (scale 1)
    x0 = world.geometry.window(head.state)[0]
    assert x0 == pytest.approx(320.0 - shift)
    box = world.render(head.state, 0.0).box_xywh
    assert box[0] == pytest.approx(280.0 + shift)   # the target moves right in the image
    assert box[1] == pytest.approx(150.0)


@pytest.mark.parametrize('pan', [0.0, 0.4, -0.5])
def test_a_pan_step_moves_the_truth_as_far_as_camera_info_says_wherever_the_window_is(world, pan) -> None:
    """The loop gain the controller sees is 1 across the frame: fx pixels per radian at the centre."""
    step = 0.01
    before = world.geometry.to_output(BOX, HeadState(pan=pan, zoom=2.0))[0]
    after = world.geometry.to_output(BOX, HeadState(pan=pan + step, zoom=2.0))[0]
    fx = CAMERA.intrinsics(2.0)[0]
    assert after - before == pytest.approx(fx * step)
    assert math.atan((after - before) / fx) == pytest.approx(step, rel=1e-4)


def test_tilt_down_moves_the_window_down_and_the_truth_up(world) -> None:
    state = HeadState(tilt=0.1)
    shift = world.geometry.focal_px * 0.1
    assert world.geometry.window(state)[1] == pytest.approx(180.0 + shift)
    assert world.render(state, 0.0).box_xywh[1] == pytest.approx(150.0 - shift)


def test_an_integer_shift_moves_the_image_content_exactly(world) -> None:
    pan, _ = world.geometry.pose(640.0 - 100.0, 360.0)   # the window's centre 100 px left
    image = world.render(HeadState(pan=pan), 0.0).image
    np.testing.assert_array_equal(image, world.source.image[180:540, 220:860])


def test_zoom_scales_the_window_and_the_truth(world) -> None:
    offset = HeadState(pan=0.05)
    wide, tele = world.render(offset, 0.0), world.render(HeadState(pan=0.05, zoom=2.0), 0.0)
    assert world.geometry.window_size(2.0) == (320.0, 180.0)
    assert tele.box_xywh[2] == pytest.approx(2 * wide.box_xywh[2])
    assert tele.box_xywh[3] == pytest.approx(2 * wide.box_xywh[3])
    # The target's offset from the image centre doubles as well: the window zooms about its centre.
    wide_off = _centre(wide.box_xywh)[0] - 320
    assert _centre(tele.box_xywh)[0] - 320 == pytest.approx(2 * wide_off)


def test_camera_info_geometry_centres_the_target_in_one_move(world) -> None:
    """The output is the pinhole CameraModel: its angular error is the pan that centres the target."""
    for zoom in (1.0, 3.0):
        state = HeadState(pan=-0.04, tilt=0.03, zoom=zoom)
        u, v = _centre(world.render(state, 0.0).box_xywh)
        pan_error, tilt_error = angular_errors(u, v, *CAMERA.intrinsics(zoom))
        moved = HeadState(pan=state.pan - pan_error, tilt=state.tilt + tilt_error, zoom=zoom)
        u, v = _centre(world.render(moved, 0.0).box_xywh)
        assert abs(u - 320) < 0.5 and abs(v - 180) < 0.5


def test_the_window_never_leaves_the_frame_the_head_stops_at_the_edge(world) -> None:
    head = _still_head(world)
    for _ in range(30):                           # right and up, far past the edge
        head.set_command(-1.5, -1.0, 0.0)
        head.step(0.1)
        x0, y0, w, h = world.geometry.window(head.state)
        assert 0 <= x0 and x0 + w <= FRAME_W + 1e-9 and 0 <= y0 and y0 + h <= FRAME_H + 1e-9
    x0, y0, w, h = world.geometry.window(head.state)
    assert x0 + w == pytest.approx(FRAME_W) and y0 == pytest.approx(0.0)
    assert head.state.pan_rate == 0.0 and head.state.tilt_rate == 0.0   # end stop
    assert world.geometry.at_edge(head.state) == (True, True)
    # The reported pose is the held one: it puts the window's centre where the window is.
    assert world.geometry.centre(head.state.pan, head.state.tilt) == pytest.approx((x0 + w / 2, y0 + h / 2))
    # Back inwards: it moves at once.
    head.set_command(0.5, 0.0, 0.0)
    head.step(0.1)
    assert world.geometry.window(head.state)[0] < x0


def test_zooming_out_at_the_edge_slides_the_window_inwards(world) -> None:
    geometry = world.geometry
    (_, u_max), _ = geometry.centre_limits(4.0)
    pan, _ = geometry.pose(u_max, 360.0)
    head = world.make_head(HeadLimits(lag_s=0.0, max_zoom_rate=5.0), HeadState(pan=pan, zoom=4.0))
    head.set_command(0.0, 0.0, -5.0)
    for _ in range(10):
        head.step(0.1)
    assert head.state.zoom == 1.0
    x0, _, w, _ = geometry.window(head.state)
    assert x0 + w == pytest.approx(FRAME_W)
    assert geometry.centre(head.state.pan, head.state.tilt)[0] == pytest.approx(FRAME_W - w / 2)


def test_the_truth_is_absent_when_it_leaves_the_window() -> None:
    far_right = (1200.0, 340.0, 60.0, 40.0)
    world = VideoWorld(StillSource([far_right, None]), CAMERA, window_fraction=0.5)
    outside = world.render(HeadState(), 0.0)       # window x 320..960
    assert not outside.visible and outside.box_xywh == (0.0, 0.0, 0.0, 0.0)
    pan, _ = world.geometry.pose(1230.0, 360.0)     # as far right as the window goes: held at 960
    inside = world.render(HeadState(pan=pan), 0.0)
    assert inside.visible and inside.box_xywh[0] == pytest.approx(1200.0 - 640.0)
    assert not world.render(HeadState(pan=pan), 0.1).visible   # the recording has no box there


def test_frame_i_is_shown_from_i_over_fps_then_held_or_looped() -> None:
    source = StillSource([BOX] * 5)
    held = VideoWorld(source, CAMERA, fps=10.0)
    assert [held.frame_index(t) for t in (0.0, 0.099, 0.1, 0.35, 0.4, 9.0)] == [0, 0, 1, 3, 4, 4]
    assert not held.ended(0.35) and held.ended(0.4)
    looped = VideoWorld(source, CAMERA, fps=10.0, end='loop')
    assert [looped.frame_index(t) for t in (0.4, 0.5, 0.7)] == [4, 0, 2] and not looped.ended(9.0)
    with pytest.raises(ValueError, match='end must be'):
        VideoWorld(source, CAMERA, end='bounce')


def test_a_window_taller_than_the_frame_is_refused() -> None:
    narrow = WindowGeometry(FRAME_W, 300, CAMERA, 0.5)
    assert 'lower window_fraction' in ' '.join(narrow.problems())
    assert 'window_fraction must be' in ' '.join(WindowGeometry(FRAME_W, FRAME_H, CAMERA, 1.5).problems())


def test_the_start_pose_centres_the_first_box(world) -> None:
    box = (900.0, 200.0, 40.0, 40.0)
    world = VideoWorld(StillSource([box]), CAMERA)
    azimuth, elevation, size = world.target_direction(0.0)
    u, v = _centre(world.render(HeadState(pan=azimuth, tilt=-elevation), 0.0).box_xywh)
    assert abs(u - 320) < 1e-6 and abs(v - 180) < 1e-6 and size > 0


def _small_sequence(folder, count: int = 4):
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 256, (240, 320, 3), dtype=np.uint8) for _ in range(count)]
    boxes = [(10.0 + 5 * i, 20.0, 30.0, 40.0) for i in range(count - 1)] + [None]
    return write_sequence(folder, frames, boxes), frames, boxes


def test_folder_and_bag_sources_give_the_same_frames_and_boxes(tmp_path) -> None:
    from siamtpn_ros.bags.seq2bag import convert
    folder, frames, boxes = _small_sequence(tmp_path / 'seq')
    bag = tmp_path / 'seq_bag'
    convert(str(folder), str(bag), fps=10.0, fmt='rgb8', progress=False)
    for source in (open_source(str(folder)), open_source(str(bag))):
        assert isinstance(source, (FolderSource, BagSource))
        assert len(source) == 4 and source.frame_size == (320, 240)
        for index in (0, 2, 1, 3):   # backwards too: a bag is read again from its start
            np.testing.assert_array_equal(source.frame(index), frames[index])
            assert source.box(index) == (pytest.approx(boxes[index]) if boxes[index] else None)


def test_unusable_sequences_are_refused_with_the_path(tmp_path) -> None:
    with pytest.raises(SequenceError, match='no such sequence'):
        open_source(str(tmp_path / 'missing'))
    folder, _, _ = _small_sequence(tmp_path / 'seq')
    (folder / 'groundtruth.txt').write_text('1,2,3,4\n')
    with pytest.raises(SequenceError, match='4 frames but 1 ground-truth lines'):
        open_source(str(folder))


def test_a_shared_uav_sequence_starts_with_its_target_centred() -> None:
    folder = require(SEQUENCES / 'uav_boat1', 'the shared UAV sequence uav_boat1')
    world = VideoWorld(open_source(str(folder)), CAMERA, fps=10.0)
    azimuth, elevation, _ = world.target_direction(0.0)
    head = world.make_head(HeadLimits(), HeadState(pan=azimuth, tilt=-elevation))
    rendered = world.render(head.state, 0.0)
    assert rendered.image.shape == (360, 640, 3) and rendered.visible
    u, v = _centre(rendered.box_xywh)
    assert abs(u - 320) < 1 and abs(v - 180) < 1
