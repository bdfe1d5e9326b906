"""tracker_node's robust_target_model parameter reaches the robust tracker, over DDS."""
import asyncio
from typing import Iterator

import pytest

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from robust_scenes import core_states, look_alike_beside_then_in_place
from siamtpn_core.robust import RobustConfig


@launch_pytest.fixture(scope='module')
def target_model_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    tracker = launch_helpers.robust_tracker(robust_target_model=True)
    return launch_helpers.isolated(ros_env, tracker)


pytestmark = pytest.mark.launch(fixture=target_model_launch)


@pytest.fixture(scope='module')
def target_model_node(target_model_launch: launch_helpers.LaunchFixture,
                      event_loop: asyncio.AbstractEventLoop) -> Iterator[launch_helpers.LaunchedTracker]:
    yield from launch_helpers.launched_tracker(target_model_launch, event_loop)


def test_the_node_tells_a_close_look_alike_from_the_target_as_the_core_tracker_does(target_model_node):
    """A look-alike of nearly the target's colours stands beside it, then takes its place: the node's
    states equal the core tracker's with the target model, which differ from those without it."""
    frames, boxes, _ = look_alike_beside_then_in_place(recolour=0.1)
    expected = core_states(RobustConfig(target_model=True), frames, boxes[0])
    assert expected != core_states(RobustConfig(target_model=False), frames, boxes[0])  # tells them apart
    assert target_model_node.states(frames, boxes[0]) == expected
