"""Data types: construction checks and the npz round trip."""

from __future__ import annotations

import numpy as np
import pytest

from server.arrays import decode_npz, encode_npz
from trainer.types import (
    Demonstration,
    DemonstrationSet,
    Fragment,
    Preference,
    Ranking,
    Trajectory,
)


def _trajectory(steps: int = 5) -> Trajectory:
    return Trajectory(
        observations=np.arange((steps + 1) * 3, dtype=np.float32).reshape(steps + 1, 3),
        actions=np.zeros((steps, 2), dtype=np.float32),
        rewards=np.arange(steps, dtype=np.float64),
        render={"qpos": np.ones((steps + 1, 4)), "seed": np.array(7, dtype=np.int64)},
    )


def test_trajectory_round_trips_through_npz() -> None:
    original = _trajectory()
    back = Trajectory.from_arrays(decode_npz(encode_npz(original.to_arrays())))
    assert back.length == 5
    np.testing.assert_array_equal(back.observations, original.observations)
    np.testing.assert_array_equal(back.rewards, original.rewards)
    assert set(back.render) == {"qpos", "seed"}
    assert int(back.render["seed"]) == 7
    assert back.true_return == 10.0


@pytest.mark.parametrize(
    ("observations", "actions", "rewards", "message"),
    [
        (np.zeros((5, 3)), np.zeros((5, 2)), None, "T \\+ 1 = 6 rows"),
        (np.zeros((1, 3)), np.zeros((0, 2)), None, "at least one step"),
        (np.zeros((6, 3)), np.zeros((5, 2)), np.zeros(4), r"rewards must have shape \[5\]"),
        (np.full((6, 3), np.nan), np.zeros((5, 2)), None, "observations contains NaN"),
        (np.zeros((6, 3)), np.zeros((5, 2)), np.full(5, np.inf), "rewards contains NaN"),
    ],
)
def test_bad_trajectories_raise(observations, actions, rewards, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Trajectory(observations, actions, rewards)


def test_from_arrays_names_unknown_and_missing_keys() -> None:
    with pytest.raises(ValueError, match="unknown trajectory arrays \\['extra'\\]"):
        Trajectory.from_arrays(
            {"observations": np.zeros(3), "actions": np.zeros(2), "extra": np.zeros(1)}
        )
    with pytest.raises(ValueError, match="missing trajectory array 'actions'"):
        Trajectory.from_arrays({"observations": np.zeros(3)})


def test_fragment_slices_and_checks_bounds() -> None:
    piece = Fragment(0, 2, 3).slice(_trajectory())
    assert piece.length == 3
    np.testing.assert_array_equal(piece.rewards, [2.0, 3.0, 4.0])
    assert piece.observations.shape == (4, 3)
    with pytest.raises(ValueError, match="runs past a trajectory of 5 steps"):
        Fragment(0, 3, 3).slice(_trajectory())
    with pytest.raises(ValueError, match="length must be >= 1"):
        Fragment(0, 0, 0)


def test_preference_better_and_worse() -> None:
    a, b = Fragment(0, 0, 2), Fragment(1, 0, 2)
    assert Preference(a, b, "b").better == b and Preference(a, b, "b").worse == a
    with pytest.raises(ValueError, match="no better fragment"):
        _ = Preference(a, b, "equal").better
    with pytest.raises(ValueError, match="choice must be"):
        Preference(a, b, "skip")  # type: ignore[arg-type]


def test_ranking_pairs_and_checks() -> None:
    assert sorted(Ranking(((2,), (0, 1))).pairs()) == [(0, 2), (1, 2)]
    with pytest.raises(ValueError, match="but only 2 exist"):
        Ranking(((0,), (2,))).check_indices(2)
    with pytest.raises(ValueError, match="must not be empty"):
        Ranking(((0,), ()))


def test_demonstration_set_splits_by_polarity() -> None:
    good, bad = _trajectory(3), _trajectory(4)
    demos = [Demonstration(bad, "negative"), Demonstration(good, "positive")]
    split = DemonstrationSet.from_demonstrations(demos)
    assert split.positives == (good,) and split.negatives == (bad,)
    with pytest.raises(ValueError, match="polarity must be"):
        Demonstration(good, "neutral")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="but only 1 exist"):
        DemonstrationSet(positives=(good,), positive_ranking=Ranking(((0,), (1,))))
