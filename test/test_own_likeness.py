"""The target's own likeness: the colour bar a box must reach to be taken for the target."""
import math

import pytest

from siamtpn_core.robust.own_likeness import OwnLikeness


def with_history(values, side: float = 40.0, **settings) -> OwnLikeness:
    own = OwnLikeness(**settings)
    for value in values:
        own.add(value, side)
    return own


def test_too_short_a_history_leaves_the_fixed_minimum() -> None:
    own = with_history([0.98] * 4, min_frames=5)
    assert own.floor is None
    assert own.bar(0.5, slack=0.1, side=40) == 0.5


def test_a_steady_target_raises_the_bar_to_its_low_quantile_less_the_slack() -> None:
    own = with_history([0.97] * 80 + [0.90] * 20, quantile=0.1)
    assert own.floor == pytest.approx(0.90, abs=0.01)
    assert own.bar(0.5, slack=0.05, side=40) == pytest.approx(0.85, abs=0.01)
    assert own.bar(0.5, slack=None, side=40) == 0.5  # the rule switched off


def test_a_changing_target_lowers_its_own_bar_but_never_below_the_minimum() -> None:
    own = with_history([0.55, 0.9, 0.6, 0.95, 0.5] * 20)
    assert own.bar(0.5, slack=0.1, side=40) == 0.5


def test_old_frames_are_forgotten_and_a_reset_forgets_all() -> None:
    own = with_history([0.6] * 50 + [0.95] * 100, frames=100)
    assert own.floor == pytest.approx(0.95)
    own.reset()
    assert own.floor is None


def test_a_box_of_another_size_than_recorded_needs_less_likeness_by_the_log_of_the_ratio() -> None:
    own = with_history([0.96] * 60, side=30.0, scale_relief=0.5)
    assert own.bar(0.5, slack=0.1, side=30) == pytest.approx(0.86)
    assert own.bar(0.5, slack=0.1, side=60) == pytest.approx(0.86 - 0.5 * math.log(2))
    assert own.bar(0.5, slack=0.1, side=15) == pytest.approx(0.86 - 0.5 * math.log(2))
    assert own.bar(0.5, slack=0.1, side=300) == 0.5
    grown = with_history([0.96] * 60, side=30.0, scale_relief=0.5)
    for _ in range(40):
        grown.add(0.96, 60.0)
    assert grown.bar(0.5, slack=0.1, side=60) == pytest.approx(0.86 - 0.5 * math.log(60 / 30))  # median 30
    for _ in range(30):
        grown.add(0.96, 60.0)
    assert grown.bar(0.5, slack=0.1, side=60) == pytest.approx(0.86)  # the record now at the new size
