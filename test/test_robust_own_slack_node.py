"""tracker_node's robust_own_slack parameter reaches the robust tracker, over DDS."""
import asyncio
from typing import Iterator

import pytest

import launch_helpers  # first: it skips the module where launch_pytest is not installed
import launch_pytest
from robust_scenes import look_alike_after_the_target
from siamtpn_core.checkpoint import DEFAULT_MODEL
from siamtpn_core.robust import RobustConfig, RobustTracker
from tracker_harness import encode


@launch_pytest.fixture(scope='module')
def own_slack_launch(ros_env: dict) -> launch_helpers.LaunchFixture:
    tracker = launch_helpers.LaunchedNode(
        'tracker_node', {'backend': 'torch', 'tracker_mode': 'robust', 'image_reliability': 'reliable',
                         'max_frame_age_ms': 0.0, 'robust_own_slack': 0.1},
        remaps=[('image', '/test/image')])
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

    def core_states(own_slack):
        core = RobustTracker.from_checkpoint(str(DEFAULT_MODEL), robust=RobustConfig(own_slack=own_slack))
        core.init(frames[0], boxes[0])
        return [core.track(frame).state.value for frame in frames[1:]]
    expected = core_states(0.1)
    assert expected != core_states(None)  # the scene tells the two apart

    own_slack_node.publish(encode(frames[0], 'rgb8'))
    ok, reason = own_slack_node.set_target(list(boxes[0]))
    assert ok, reason
    states = [own_slack_node.publish(encode(frame, 'rgb8'))['state'] for frame in frames[1:]]
    assert states == expected
