"""The reward MLP: encodings, running normalisation, batched fragment returns."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from trainer.config import RewardNetConfig
from trainer.reward_net import RewardNet, TransitionBatch, fragment_returns
from trainer.types import Trajectory

BOX_OBS = gym.spaces.Box(-np.inf, np.inf, (3,))
BOX_ACT = gym.spaces.Box(-1.0, 1.0, (2,))


def _trajectory(rng: np.random.Generator, steps: int) -> Trajectory:
    return Trajectory(
        rng.normal(size=(steps + 1, 3)).astype(np.float32),
        rng.uniform(-1, 1, size=(steps, 2)).astype(np.float32),
    )


def test_fragment_returns_sum_per_step_rewards_in_one_batch() -> None:
    rng = np.random.default_rng(0)
    model = RewardNet(BOX_OBS, BOX_ACT)
    trajectories = [_trajectory(rng, n) for n in (1, 4, 7)]
    with torch.no_grad():
        batched = fragment_returns(model, trajectories)
        one_by_one = [
            model(
                torch.as_tensor(t.observations[:-1]),
                torch.as_tensor(t.actions),
                torch.as_tensor(t.observations[1:]),
            ).sum()
            for t in trajectories
        ]
    assert batched.shape == (3,)
    np.testing.assert_allclose(batched.numpy(), torch.stack(one_by_one).numpy(), rtol=1e-5)


def test_running_normaliser_matches_statistics_of_all_data() -> None:
    rng = np.random.default_rng(1)
    model = RewardNet(BOX_OBS, BOX_ACT)
    chunks = [rng.normal(loc=5.0, scale=3.0, size=(n, 3)) for n in (10, 1, 37)]
    for chunk in chunks:
        model.update_normalizer(chunk)
    everything = np.concatenate(chunks)
    np.testing.assert_allclose(model.obs_mean.numpy(), everything.mean(0), rtol=1e-5)
    np.testing.assert_allclose(model.obs_var.numpy(), everything.var(0), rtol=1e-5)


def test_normalisation_makes_the_reward_invariant_to_observation_offsets() -> None:
    rng = np.random.default_rng(2)
    torch.manual_seed(0)
    plain = RewardNet(BOX_OBS, BOX_ACT)
    shifted = RewardNet(BOX_OBS, BOX_ACT)
    shifted.load_state_dict(plain.state_dict())
    obs = rng.normal(size=(50, 3)).astype(np.float32)
    plain.update_normalizer(obs)
    shifted.update_normalizer(obs + 100.0)
    act = torch.zeros(50, 2)
    with torch.no_grad():
        a = plain(torch.as_tensor(obs), act, torch.as_tensor(obs))
        b = shifted(torch.as_tensor(obs + 100.0), act, torch.as_tensor(obs + 100.0))
    np.testing.assert_allclose(a.numpy(), b.numpy(), rtol=1e-4, atol=1e-5)


def test_discrete_spaces_are_one_hot_and_inputs_configurable() -> None:
    obs_space, act_space = gym.spaces.Discrete(48), gym.spaces.Discrete(4)
    full = RewardNet(obs_space, act_space)
    assert full.mlp[0].in_features == 48 + 4 + 48
    state_only = RewardNet(obs_space, act_space, RewardNetConfig(inputs=("next_obs",)))
    assert state_only.mlp[0].in_features == 48
    cells = torch.tensor([36, 24, 47])
    with torch.no_grad():
        rewards = state_only(cells, torch.tensor([0, 1, 2]), cells)
        same_state = state_only(torch.tensor([1, 2, 3]), torch.tensor([3, 3, 3]), cells)
    assert rewards.shape == (3,)
    torch.testing.assert_close(rewards, same_state)  # only s' matters


def test_bad_config_and_batches_raise() -> None:
    with pytest.raises(ValueError, match="Input should be 'obs', 'act' or 'next_obs'"):
        RewardNetConfig(inputs=("obs", "reward"))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="repeat a name"):
        RewardNetConfig(inputs=("obs", "obs"))
    with pytest.raises(ValueError, match="at least 1 item"):
        RewardNetConfig(inputs=())
    with pytest.raises(ValueError, match="at least one trajectory"):
        TransitionBatch.from_trajectories([])
    with pytest.raises(TypeError, match="MultiBinary spaces are supported, got Text"):
        RewardNet(gym.spaces.Text(3), BOX_ACT)  # Dict and Tuple reach it flattened
