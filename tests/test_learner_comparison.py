"""The comparison's medians: a seed that never reached 1 mm is censored, not dropped."""

from __future__ import annotations

import pytest

from neuromotor.experiments.learner_comparison import _median


def test_median_counts_a_seed_that_never_got_there_as_the_latest():
    # 5 seeds, 2 never reached: the middle value is the third smallest of the reached ones
    assert _median([2080, None, 11120, 2240, None]) == 11120
    # dropping the censored seeds instead would give 2240, too optimistic
    assert _median([2080, 2240, 11120]) == 2240


def test_median_is_unknown_once_the_middle_seed_never_got_there():
    assert _median([1.0, None, None]) is None
    assert _median([1.0, 2.0, None, None]) is None  # even count: mean of 2.0 and inf
    assert _median([]) is None


def test_median_of_plain_values():
    assert _median([3.0, 1.0, 2.0]) == pytest.approx(2.0)
    assert _median([1.0, 2.0, 3.0, 4.0]) == pytest.approx(2.5)
