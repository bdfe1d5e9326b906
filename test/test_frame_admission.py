"""Which frames tracker_node tracks: stray sizes, rescaled streams and stamps of another clock."""
import pytest

from siamtpn_ros.tracking.frame_admission import (MAX_PLAUSIBLE_AGE_MS, ResolutionGate, SizeVerdict,
                                                  StampJudge, too_small)
from siamtpn_ros.tracking.transport_losses import MAX_PLAUSIBLE_GAP, TransportLosses


def test_same_aspect_ratio_rescales_the_track() -> None:
    gate = ResolutionGate(frames_to_restart=3)
    decision = gate.decide((720, 1280), (360, 640))
    assert decision.verdict is SizeVerdict.RESCALE and decision.scale == (0.5, 0.5)
    assert gate.decide((720, 1280), (1080, 1920)).scale == (1.5, 1.5)


def test_a_stray_shape_is_ignored_until_it_persists() -> None:
    gate = ResolutionGate(frames_to_restart=3)
    track = (240, 320)
    verdicts = [gate.decide(track, size).verdict for size in
                [(100, 300), (100, 300), track, (100, 300), (50, 300), (100, 300), (100, 300), (100, 300)]]
    assert verdicts == [SizeVerdict.IGNORE, SizeVerdict.IGNORE, SizeVerdict.TRACK, SizeVerdict.IGNORE,
                        SizeVerdict.IGNORE, SizeVerdict.IGNORE, SizeVerdict.IGNORE, SizeVerdict.RESTART]
    assert gate.decide(None, (100, 300)).verdict is SizeVerdict.TRACK  # nothing tracked: any size goes


@pytest.mark.parametrize('size, small', [((3, 3), True), ((31, 640), True), ((32, 32), False),
                                         ((720, 1280), False)])
def test_frames_too_small_to_crop(size, small) -> None:
    assert too_small(*size) is small


@pytest.mark.parametrize('age, plausible', [(None, False), (-5000.0, False), (-200.0, True), (0.0, True),
                                            (2500.0, True), (MAX_PLAUSIBLE_AGE_MS + 1, False),
                                            (1.797e12, False)])
def test_stamp_ages_of_another_clock_are_not_judged(age, plausible) -> None:
    assert (StampJudge().plausible(age) is not None) is plausible


def test_the_foreign_clock_is_reported_once() -> None:
    judge = StampJudge()
    assert [judge.first_foreign(a) for a in (10.0, 1.8e12, 1.8e12, -1e9)] == [False, True, False, False]


def test_transport_losses_are_the_gaps_in_the_publisher_sequence() -> None:
    losses = TransportLosses()
    assert [losses.record(n) for n in (1, 2, 5, 6, 10)] == [0, 0, 2, 0, 3] and losses.lost == 5
    assert losses.record(None) == 0 and losses.record(0) == 0  # numbers not provided
    assert losses.record(3) == 0 and losses.record(4) == 0  # a restarted publisher starts over
    assert losses.record(4 + MAX_PLAUSIBLE_GAP + 1) == 0  # another publisher's numbers
    assert losses.lost == 5
