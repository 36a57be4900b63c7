"""Idempotency keys are pure functions of their arguments; checkpoint state round-trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from trainer.daemon.keys import idempotency_key
from trainer.daemon.ledger import FeedbackLedger, StoredPreference
from trainer.daemon.state import DaemonState
from trainer.types import Trajectory


def test_keys_are_stable_and_distinct() -> None:
    key = idempotency_key("run-a", 3, "query", 7)
    assert key == idempotency_key("run-a", 3, "query", 7)
    others = {
        idempotency_key("run-b", 3, "query", 7),
        idempotency_key("run-a", 4, "query", 7),
        idempotency_key("run-a", 3, "trajectory", 7),
        idempotency_key("run-a", 3, "query", 8),
        # Joined naively, ("run-a1", 3) and ("run-a", 13) could collide; they must not.
        idempotency_key("run-a1", 3, "query", 7),
    }
    assert key not in others
    assert len(others) == 5
    assert len(key) <= 200  # the server's limit


@pytest.mark.parametrize(
    ("run", "iteration", "index", "message"),
    [("", 0, 0, "run name"), ("r", -1, 0, ">= 0"), ("r", 0, -2, ">= 0")],
)
def test_bad_key_parts_are_rejected(run: str, iteration: int, index: int, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        idempotency_key(run, iteration, "trajectory", index)


def trajectory(seed: int) -> Trajectory:
    rng = np.random.default_rng(seed)
    return Trajectory(rng.integers(0, 48, 6), rng.integers(0, 4, 5), rng.normal(size=5))


def test_state_round_trips_through_a_directory(tmp_path: Path) -> None:
    rng = np.random.default_rng(42)
    rng.random(3)
    ledger = FeedbackLedger(
        cursor=9, preferences=[StoredPreference(1, 2, (5, 0, 2), (6, 1, 2), "b")]
    )
    state = DaemonState(
        iteration=2,
        rng_state=dict(rng.bit_generator.state),
        pool=[trajectory(0), trajectory(1)],
        pool_ids=[5, 6],
        new_trajectories=[trajectory(2)],
        ledger=ledger,
        delivered=1,
        metrics=[{"iteration": 1, "reward_loss_last": 0.25}],
    )
    state.save(tmp_path)
    loaded = DaemonState.load(tmp_path)
    assert (loaded.iteration, loaded.pool_ids, loaded.delivered) == (2, [5, 6], 1)
    assert loaded.metrics == state.metrics
    assert loaded.ledger.preferences == ledger.preferences
    for mine, theirs in zip(
        state.pool + state.new_trajectories, loaded.pool + loaded.new_trajectories, strict=True
    ):
        np.testing.assert_array_equal(mine.observations, theirs.observations)
        np.testing.assert_array_equal(mine.actions, theirs.actions)
        np.testing.assert_array_equal(mine.rewards, theirs.rewards)
    # The restored Generator continues exactly where the saved one was.
    resumed = np.random.default_rng()
    resumed.bit_generator.state = loaded.rng_state
    np.testing.assert_array_equal(resumed.random(4), rng.random(4))
    assert loaded.label == "it0002"


def test_inconsistent_state_is_rejected() -> None:
    with pytest.raises(ValueError, match="server ids"):
        DaemonState(pool=[trajectory(0)], pool_ids=[])
    with pytest.raises(ValueError, match="delivered"):
        DaemonState(delivered=1)


def test_a_grown_pool_reuses_the_previous_checkpoints_files(tmp_path: Path) -> None:
    first, second, fresh = tmp_path / "first", tmp_path / "second", tmp_path / "fresh"
    for directory in (first, second, fresh):
        directory.mkdir()
    pool = [trajectory(0), trajectory(1)]
    DaemonState(pool=pool[:1], pool_ids=[7]).save(first)
    DaemonState(pool=pool, pool_ids=[7, 8]).save(second, previous=first)
    # A pool that does not extend the previous one (other ids) is written afresh.
    DaemonState(pool=pool, pool_ids=[9, 8]).save(fresh, previous=first)
    shared = (first / "pool/000000.npz").stat().st_ino
    assert (second / "pool/000000.npz").stat().st_ino == shared
    assert (fresh / "pool/000000.npz").stat().st_ino != shared
    for directory in (second, fresh):
        loaded = DaemonState.load(directory)
        for mine, theirs in zip(pool, loaded.pool, strict=True):
            np.testing.assert_array_equal(mine.actions, theirs.actions)
