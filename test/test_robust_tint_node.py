"""tracker_node's robust_tint_slack parameter reaches the robust tracker, over DDS."""
import asyncio
from typing import Iterator

import pytest

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from robust_scenes import core_states, look_alike_after_the_target
from siamtpn_core.robust import RobustConfig


@launch_pytest.fixture(scope='module')
def tint_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    tracker = launch_helpers.robust_tracker(robust_tint_slack=-1.0)
    return launch_helpers.isolated(ros_env, tracker)


pytestmark = pytest.mark.launch(fixture=tint_launch)


@pytest.fixture(scope='module')
def tint_node(tint_launch: launch_helpers.LaunchFixture,
              event_loop: asyncio.AbstractEventLoop) -> Iterator[launch_helpers.LaunchedTracker]:
    yield from launch_helpers.launched_tracker(tint_launch, event_loop)


def test_the_node_with_the_rule_off_follows_a_slightly_recoloured_look_alike_as_the_core_tracker_does(
        tint_node):
    """A look-alike of nearly the target's colours comes into view where the target vanished: with
    robust_tint_slack negative the node's states equal the core tracker's without the mean-chroma rule,
    which differ from those of the default (the rule on)."""
    frames, boxes, _ = look_alike_after_the_target(recolour=0.1, seed=7)
    expected = core_states(RobustConfig(tint_slack=None), frames, boxes[0])
    assert expected != core_states(RobustConfig(), frames, boxes[0])  # the rule changes what happens
    assert tint_node.states(frames, boxes[0]) == expected
