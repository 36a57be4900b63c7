"""The baseline losses plugged into the real reward model and dataset, trained for real."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from trainer.baselines.ailp import AilpLoss
from trainer.baselines.bradley_terry import BradleyTerryLoss
from trainer.baselines.deep_irl import MaxEntIrlLoss
from trainer.baselines.fixed_epochs import steps_per_epoch, train_fixed_epochs
from trainer.baselines.schedule import deepirl_then_rlhf_phase
from trainer.config import RewardTrainingConfig
from trainer.dataset import FeedbackDataset
from trainer.reward_net import RewardNet, fragment_returns
from trainer.types import Fragment, Preference, Trajectory

OBS, ACT = gym.spaces.Discrete(12), gym.spaces.Discrete(4)
LENGTH = 8


def _walk(cells: np.ndarray) -> Trajectory:
    """A trajectory visiting ``cells`` (``[LENGTH + 1]``); the true reward is the cell reached."""
    return Trajectory(cells, np.zeros(LENGTH, dtype=np.int64), cells[1:].astype(float))


def _dataset(rng: np.random.Generator, *, n_prefs: int, n_demos: int) -> FeedbackDataset:
    agent = tuple(_walk(rng.integers(0, 8, LENGTH + 1)) for _ in range(16))
    positives = tuple(_walk(np.full(LENGTH + 1, 11)) for _ in range(n_demos))
    preferences = []
    for _ in range(n_prefs):
        i, j = rng.integers(0, len(agent), 2)
        a, b = Fragment(int(i), 0, 4), Fragment(int(j), 4, 4)
        gap = a.slice(agent[i]).true_return - b.slice(agent[j]).true_return
        if gap != 0:
            preferences.append(Preference(a, b, "a" if gap > 0 else "b"))
    return FeedbackDataset(agent=agent, preferences=tuple(preferences), positives=positives)


def _model() -> RewardNet:
    torch.manual_seed(0)
    return RewardNet(OBS, ACT)


def _cell_reward(model: RewardNet, cell: int) -> float:
    with torch.no_grad():
        return float(fragment_returns(model, [_walk(np.full(LENGTH + 1, cell))])[0]) / LENGTH


def test_deep_irl_fixed_epochs_raise_demonstrated_cells_above_agent_cells() -> None:
    rng = np.random.default_rng(0)
    data, model = _dataset(rng, n_prefs=0, n_demos=2), _model()
    config = RewardTrainingConfig(batch_agent=8)
    result = train_fixed_epochs(
        model,
        data,
        epochs=20,
        sources=("positive", "agent"),
        loss_factory=MaxEntIrlLoss,
        rng=rng,
        config=config,
    )
    # 16 agent trajectories in batches of 8 make an epoch of 2 steps.
    assert result.steps == 40 and result.stop_reason == "max_epochs"
    assert result.losses[-1] < result.losses[0]
    assert _cell_reward(model, 11) > max(_cell_reward(model, c) for c in range(8))


def test_bradley_terry_learns_the_preferred_order() -> None:
    rng = np.random.default_rng(1)
    data, model = _dataset(rng, n_prefs=128, n_demos=0), _model()
    result = train_fixed_epochs(
        model, data, epochs=60, sources=("preferences",), loss_factory=BradleyTerryLoss, rng=rng
    )
    assert result.losses[-1] < 0.5 * result.losses[0]
    rewards = [_cell_reward(model, c) for c in range(8)]
    # The true reward is the cell number: higher cells should mostly get higher learnt reward.
    assert np.corrcoef(rewards, np.arange(8))[0, 1] > 0.8


def test_ailp_uses_demonstrations_and_preferences() -> None:
    rng = np.random.default_rng(2)
    data, model = _dataset(rng, n_prefs=64, n_demos=2), _model()
    result = train_fixed_epochs(
        model,
        data,
        epochs=30,
        sources=("positive", "agent", "preferences"),
        loss_factory=AilpLoss,
        rng=rng,
    )
    assert result.losses[-1] < result.losses[0]
    assert _cell_reward(model, 11) > max(_cell_reward(model, c) for c in range(8))
    rewards = [_cell_reward(model, c) for c in range(8)]
    assert np.corrcoef(rewards, np.arange(8))[0, 1] > 0.5


def test_losses_name_what_a_batch_lacks() -> None:
    rng = np.random.default_rng(3)
    data = _dataset(rng, n_prefs=0, n_demos=0)
    with pytest.raises(ValueError, match="DeepIRL needs positive demonstrations"):
        train_fixed_epochs(
            _model(), data, epochs=1, sources=("agent",), loss_factory=MaxEntIrlLoss, rng=rng
        )


def test_steps_per_epoch_follows_the_largest_source_read() -> None:
    data = _dataset(np.random.default_rng(4), n_prefs=100, n_demos=3)
    config = RewardTrainingConfig(batch_positive=2, batch_agent=5, batch_preferences=64)
    n_prefs = len(data.strict_preferences)
    assert steps_per_epoch(data, config, ("positive",)) == 2
    assert steps_per_epoch(data, config, ("positive", "agent")) == 4  # 16 agent / 5 per batch
    assert steps_per_epoch(data, config, ("preferences",)) == -(-n_prefs // 64)
    assert steps_per_epoch(data, config, ("negative",)) == 0
    with pytest.raises(ValueError, match="unknown data sources"):
        steps_per_epoch(data, config, ("demos",))


def test_deepirl_then_rlhf_switches_half_way() -> None:
    phases = [deepirl_then_rlhf_phase(i, 8) for i in range(1, 9)]
    assert phases == ["deepirl"] * 4 + ["rlhf"] * 4
    assert deepirl_then_rlhf_phase(1, 1) == "deepirl"
    assert deepirl_then_rlhf_phase(3, 4, switch_iteration=2) == "rlhf"
    with pytest.raises(ValueError, match=r"iteration must lie in 1\.\.8"):
        deepirl_then_rlhf_phase(9, 8)
