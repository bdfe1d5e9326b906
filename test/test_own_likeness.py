"""The target's own likeness: the colour bar a box must reach to be taken for the target."""
import pytest

from siamtpn_core.robust.own_likeness import OwnLikeness


def with_history(values, **settings) -> OwnLikeness:
    own = OwnLikeness(**settings)
    for value in values:
        own.add(value)
    return own


def test_too_short_a_history_leaves_the_fixed_minimum() -> None:
    own = with_history([0.98] * 4, min_frames=5)
    assert own.floor is None
    assert own.bar(0.5, slack=0.1) == 0.5


def test_a_steady_target_raises_the_bar_to_its_low_quantile_less_the_slack() -> None:
    own = with_history([0.97] * 80 + [0.90] * 20, quantile=0.1)
    assert own.floor == pytest.approx(0.90, abs=0.01)
    assert own.bar(0.5, slack=0.05) == pytest.approx(0.85, abs=0.01)
    assert own.bar(0.5, slack=None) == 0.5  # the rule switched off


def test_a_changing_target_lowers_its_own_bar_but_never_below_the_minimum() -> None:
    own = with_history([0.55, 0.9, 0.6, 0.95, 0.5] * 20)
    assert own.bar(0.5, slack=0.1) == 0.5


def test_old_frames_are_forgotten_and_a_reset_forgets_all() -> None:
    own = with_history([0.6] * 50 + [0.95] * 100, frames=100)
    assert own.floor == pytest.approx(0.95)
    own.reset()
    assert own.floor is None
