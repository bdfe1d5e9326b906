"""tracker_node's robust_own_slack parameter reaches the robust tracker, over DDS."""
import asyncio
from typing import Iterator

import pytest

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from robust_scenes import core_states, look_alike_after_the_target
from siamtpn_core.robust import RobustConfig


@launch_pytest.fixture(scope='module')
def own_slack_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    tracker = launch_helpers.robust_tracker(robust_own_slack=0.1)
    return launch_helpers.isolated(ros_env, tracker)


pytestmark = pytest.mark.launch(fixture=own_slack_launch)


@pytest.fixture(scope='module')
def own_slack_node(own_slack_launch: launch_helpers.LaunchFixture,
                   event_loop: asyncio.AbstractEventLoop) -> Iterator[launch_helpers.LaunchedTracker]:
    yield from launch_helpers.launched_tracker(own_slack_launch, event_loop)


def test_the_node_refuses_a_look_alike_as_the_core_tracker_with_the_same_slack_does(own_slack_node):
    """The target is followed for 2 s and vanishes; a look-alike of close colours comes in. The node's
    states equal the core tracker's with own_slack 0.1, which differ from those without the rule."""
    frames, boxes, _ = look_alike_after_the_target()
    expected = core_states(RobustConfig(own_slack=0.1), frames, boxes[0])
    assert expected != core_states(RobustConfig(own_slack=None), frames, boxes[0])  # tells them apart
    assert own_slack_node.states(frames, boxes[0]) == expected
