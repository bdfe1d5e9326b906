"""tracker_node's robust_target_model parameter reaches the robust tracker, over DDS."""
import asyncio
from typing import Iterator

import pytest

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from robust_scenes import close_look_alike_beside_then_in_place
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.robust import RobustConfig, RobustTracker
from tracker_harness import encode


@launch_pytest.fixture(scope='module')
def target_model_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    tracker = launch_helpers.LaunchedNode(
        'tracker_node', {'backend': 'torch', 'tracker_mode': 'robust', 'image_reliability': 'reliable',
                         'max_frame_age_ms': 0.0, 'robust_target_model': True},
        remaps=[('image', '/test/image')])
    return launch_helpers.isolated(ros_env, tracker)


pytestmark = pytest.mark.launch(fixture=target_model_launch)


@pytest.fixture(scope='module')
def target_model_node(target_model_launch: launch_helpers.LaunchFixture,
                      event_loop: asyncio.AbstractEventLoop) -> Iterator[launch_helpers.LaunchedTracker]:
    yield from launch_helpers.launched_tracker(target_model_launch, event_loop)


def test_the_node_tells_a_close_look_alike_from_the_target_as_the_core_tracker_does(target_model_node):
    """A look-alike of nearly the target's colours stands beside it, then takes its place: the node's
    states equal the core tracker's with the target model, which differ from those without it."""
    frames, boxes, _ = close_look_alike_beside_then_in_place()

    def core_states(target_model: bool):
        settings = RobustConfig(target_model=target_model)
        core = RobustTracker.from_checkpoint(str(DEFAULT_MODEL), robust=settings)
        core.init(frames[0], boxes[0])
        return [core.track(frame).state.value for frame in frames[1:]]
    expected = core_states(True)
    assert expected != core_states(False)  # the scene tells the two apart

    target_model_node.publish(encode(frames[0], 'rgb8'))
    ok, reason = target_model_node.set_target(list(boxes[0]))
    assert ok, reason
    states = [target_model_node.publish(encode(frame, 'rgb8'))['state'] for frame in frames[1:]]
    assert states == expected
