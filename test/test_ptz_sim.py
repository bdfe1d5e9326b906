"""The virtual PTZ camera: scene geometry and signs, head dynamics (ptz_sim_node: test_ptz_sim_node.py)."""
import math

import numpy as np
import pytest

from siamtpn_ros.ptz.ptz_scene import CameraModel, HeadLimits, HeadState, PtzHead, PtzWorld


@pytest.fixture(scope='module')
def world() -> PtzWorld:
    return PtzWorld(seed=4, camera=CameraModel(320, 180, 60.0), panorama_width=2048)


def _looking_at_target(world: PtzWorld, **change) -> HeadState:
    azimuth, elevation, _ = world.target_direction(0.0)
    state = HeadState(pan=azimuth, tilt=-elevation)
    for key, value in change.items():
        setattr(state, key, getattr(state, key) + value)
    return state


def _centre(box):
    return box[0] + box[2] / 2, box[1] + box[3] / 2


def test_target_straight_ahead_is_centred(world) -> None:
    rendered = world.render(_looking_at_target(world), 0.0)
    assert rendered.visible
    u, v = _centre(rendered.box_xywh)
    assert abs(u - 160) < 3 and abs(v - 90) < 3


def test_rep103_signs_pan_left_moves_target_right_tilt_down_moves_it_up(world) -> None:
    base = _centre(world.render(_looking_at_target(world), 0.0).box_xywh)
    panned = _centre(world.render(_looking_at_target(world, pan=0.1), 0.0).box_xywh)
    tilted = _centre(world.render(_looking_at_target(world, tilt=0.1), 0.0).box_xywh)
    fx = world.camera.intrinsics(1.0)[0]
    assert panned[0] - base[0] == pytest.approx(fx * math.tan(0.1), abs=2.0)
    assert base[1] - tilted[1] == pytest.approx(fx * math.tan(0.1), abs=2.0)


def test_zoom_scales_the_target_and_the_render_is_deterministic(world) -> None:
    wide = world.render(_looking_at_target(world), 0.0)
    tele = world.render(_looking_at_target(world, zoom=1.0), 0.0)  # zoom 2
    assert tele.box_xywh[2] == pytest.approx(2 * wide.box_xywh[2], rel=0.1)
    again = PtzWorld(seed=4, camera=CameraModel(320, 180, 60.0), panorama_width=2048)
    np.testing.assert_array_equal(again.render(_looking_at_target(again), 0.0).image, wide.image)


def _wholly_in_view(world: PtzWorld, head: HeadState, t: float) -> bool:
    x, y, w, h = world.render(head, t).box_xywh
    return w > 0 and x > 0 and y > 0 and x + w < world.camera.width and y + h < world.camera.height


def test_the_target_sweep_bounds_how_far_the_target_strays_from_a_still_head() -> None:
    camera = CameraModel(320, 180, 60.0)
    times = np.arange(0.0, 300.0, 1.0)
    wide = PtzWorld(seed=7, camera=camera, target_speed=0.3, distractors=0, panorama_width=2048)
    narrow = PtzWorld(seed=7, camera=camera, target_speed=0.3, distractors=0, panorama_width=2048,
                      target_sweep_deg=12.0)
    wide_head, narrow_head = _looking_at_target(wide), _looking_at_target(narrow)
    assert not all(_wholly_in_view(wide, wide_head, t) for t in times)   # the default leaves the view
    assert all(_wholly_in_view(narrow, narrow_head, t) for t in times)
    np.testing.assert_array_equal(narrow.panorama, wide.panorama)


def test_head_follows_commands_with_lag_limits_and_timeout() -> None:
    head = PtzHead(HeadLimits(max_pan_rate=1.0, max_zoom_rate=5.0, lag_s=0.1, zoom_range=(1.0, 2.0),
                              command_timeout_s=0.5))
    head.set_command(5.0, 0.0, 10.0)
    head.step(0.05)
    assert 0 < head.state.pan_rate < 1.0           # first-order lag
    for _ in range(40):
        head.step(0.05)
        if head.command_age < 0.5:
            assert head.state.pan_rate <= 1.0 + 1e-12
    assert head.state.zoom == 2.0                 # zoom range
    assert abs(head.state.pan_rate) < 0.01        # commands stopped 1.5 s ago: the head stopped
