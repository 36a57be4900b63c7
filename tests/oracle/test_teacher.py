"""The synthetic teacher: Bernoulli(sigmoid(beta * (R_a - R_b))) and its B-Pref noise models."""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from oracle.teacher import Teacher

DRAWS = 4000


def rates(teacher: Teacher, return_a: float, return_b: float, seed: int = 0) -> Counter[str]:
    rng = np.random.default_rng(seed)
    return Counter[str](teacher.choose(return_a, return_b, rng) for _ in range(DRAWS))


def assert_rate(count: int, p: float) -> None:
    """The count of DRAWS Bernoulli(p) draws lies within 4.5 binomial standard errors."""
    tolerance = 4.5 * math.sqrt(max(p * (1 - p), 1e-12) / DRAWS)
    assert abs(count / DRAWS - p) <= tolerance, (count / DRAWS, p)


def sigmoid(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-x))


@pytest.mark.parametrize("beta", [1.0, 0.3, 2.5])
@pytest.mark.parametrize("difference", [-4.0, -1.0, -0.25, 0.0, 0.5, 2.0])
def test_preference_rates_match_the_sigmoid_of_the_scaled_return_difference(
    beta: float, difference: float
) -> None:
    seed = int(100 + 8 * difference + beta)
    counts = rates(Teacher(beta=beta), 10.0 + difference, 10.0, seed=seed)
    assert counts["a"] + counts["b"] == DRAWS
    assert_rate(counts["a"], sigmoid(beta * difference))


def test_the_default_is_the_papers_oracle() -> None:
    counts = rates(Teacher(), 1.5, 0.5)
    assert set(counts) <= {"a", "b"}
    assert_rate(counts["a"], sigmoid(1.0))


@pytest.mark.parametrize("mistake_prob", [0.1, 0.5, 1.0])
def test_mistakes_flip_the_answer(mistake_prob: float) -> None:
    p = sigmoid(1.5)
    counts = rates(Teacher(mistake_prob=mistake_prob), 1.5, 0.0)
    assert_rate(counts["a"], (1 - mistake_prob) * p + mistake_prob * (1 - p))


def test_a_rational_teacher_always_picks_the_higher_return_and_flips_a_coin_on_ties() -> None:
    teacher = Teacher(beta=math.inf)
    assert rates(teacher, 0.001, 0.0)["a"] == DRAWS
    assert rates(teacher, -1e6, 1e6)["b"] == DRAWS
    assert_rate(rates(teacher, 3.0, 3.0)["a"], 0.5)


def test_beta_zero_answers_at_random() -> None:
    assert_rate(rates(Teacher(beta=0.0), 100.0, -100.0)["a"], 0.5)


def test_close_returns_are_called_equal() -> None:
    teacher = Teacher(equal_threshold=0.5, mistake_prob=0.3)
    assert rates(teacher, 1.0, 1.4)["equal"] == DRAWS
    assert rates(teacher, 1.0, 1.0)["equal"] == DRAWS
    beyond = rates(teacher, 1.0, 1.5)  # the threshold is strict
    assert beyond["equal"] == 0
    p = sigmoid(-0.5)
    assert_rate(beyond["a"], 0.7 * p + 0.3 * (1 - p))


def test_exact_ties_are_called_equal_when_asked() -> None:
    teacher = Teacher(equal_ties=True, mistake_prob=0.3)
    assert rates(teacher, 32.0, 32.0)["equal"] == DRAWS
    near = rates(teacher, 32.0, 31.0)  # one step apart is no tie
    assert near["equal"] == 0
    p = sigmoid(1.0)
    assert_rate(near["a"], 0.7 * p + 0.3 * (1 - p))


def test_queries_where_both_fragments_are_poor_are_skipped() -> None:
    teacher = Teacher(skip_threshold=-5.0, equal_threshold=1.0)
    assert rates(teacher, -6.0, -20.0)["skip"] == DRAWS
    assert rates(teacher, -5.2, -5.3)["skip"] == DRAWS  # skipping comes before "equal"
    one_good = rates(teacher, -5.0, -20.0)
    assert one_good["skip"] == 0
    assert_rate(one_good["a"], sigmoid(15.0))


@given(
    st.floats(-1e6, 1e6),
    st.floats(-1e6, 1e6),
    st.floats(0.0, 50.0),
    st.floats(0.0, 1.0),
)
def test_probabilities_form_a_distribution(a: float, b: float, beta: float, mistake: float) -> None:
    probabilities = Teacher(beta=beta, mistake_prob=mistake).probabilities(a, b)
    assert all(0.0 <= p <= 1.0 for p in probabilities.values())
    assert math.isclose(sum(probabilities.values()), 1.0)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"beta": -1.0}, "beta"),
        ({"beta": math.nan}, "beta"),
        ({"mistake_prob": 1.5}, "mistake_prob"),
        ({"equal_threshold": -0.1}, "equal_threshold"),
        ({"skip_threshold": math.inf}, "skip_threshold"),
    ],
)
def test_bad_settings_are_rejected_by_name(kwargs: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Teacher(**kwargs)


def test_non_finite_returns_are_rejected() -> None:
    with pytest.raises(ValueError, match="return_b"):
        Teacher().choose(0.0, math.nan, np.random.default_rng(0))
