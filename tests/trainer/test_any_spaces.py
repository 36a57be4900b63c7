"""Spaces beyond Box and Discrete: Dict observations are flattened, MultiDiscrete and MultiBinary
actions and uint8 image observations reach the reward model, which can learn from them, and the
agent trains on them."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from server.arrays import validate_trajectory
from trainer.config import LoopConfig
from trainer.envs.ref import EnvRef
from trainer.envs.resolve import resolve_env
from trainer.envs.spec import array_spec
from trainer.parts import build_loop_parts
from trainer.reward_net import RewardNet, TransitionBatch
from trainer.rollout import collect_trajectories
from trainer.types import Trajectory

DICT_GRID = "tests.support.any_envs:DictGrid"
PIXEL_LAMP = "tests.support.any_envs:PixelLamp"
HORIZON = 20


def resolved(spec: str) -> EnvRef:
    return resolve_env(spec, horizon=HORIZON)


def test_dict_observations_are_flattened_and_declared_as_a_float_box() -> None:
    spec = array_spec(resolved(DICT_GRID))
    assert spec.observation_space.kind == "box"
    assert spec.observation_space.shape == [2 + 3]  # the Box part and a one-hot Discrete
    assert spec.action_space.kind == "multi_discrete" and spec.action_space.nvec == [3, 3]


def test_image_observations_and_multi_binary_actions_are_declared() -> None:
    spec = array_spec(resolved(PIXEL_LAMP))
    assert spec.observation_space.kind == "box" and spec.observation_space.dtype == "uint8"
    assert spec.observation_space.shape == [16, 16, 3]
    assert spec.action_space.kind == "multi_binary" and spec.action_space.shape == [3]


def random_trajectories(env: EnvRef, n_steps: int) -> list[Trajectory]:
    parts = build_loop_parts(env, LoopConfig(n_envs=2, rollout_steps=100, iterations=1))
    try:
        return collect_trajectories(parts.recorder, None, n_steps, rng=np.random.default_rng(0))
    finally:
        parts.close()


@pytest.mark.parametrize("spec", [DICT_GRID, PIXEL_LAMP])
def test_rollouts_upload_as_the_declared_arrays(spec: str) -> None:
    env = resolved(spec)
    trajectories = random_trajectories(env, 4 * HORIZON)
    assert len(trajectories) == 4 and all(t.length == HORIZON for t in trajectories)
    for trajectory in trajectories:
        validate_trajectory(trajectory.to_arrays(), array_spec(env))  # raises if not


def fit_to_true_reward(model: RewardNet, trajectories: list[Trajectory]) -> float:
    """Fit per-transition rewards to the true ones by pairwise preferences (Bradley-Terry);
    return the share of held-out transition pairs the model orders as the true reward does."""
    batch = TransitionBatch.from_trajectories(trajectories)
    truth = torch.as_tensor(np.concatenate([t.rewards for t in trajectories]))
    model.update_normalizer(batch.obs.numpy())
    generator = torch.Generator().manual_seed(0)
    rows = len(truth)
    train, test = torch.arange(rows) < rows * 3 // 4, torch.arange(rows) >= rows * 3 // 4
    optimiser = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(300):
        i, j = (torch.randint(0, rows, (256,), generator=generator) for _ in range(2))
        keep = train[i] & train[j] & (truth[i] != truth[j])
        rewards = model.batch_rewards(batch)
        margin = (rewards[i] - rewards[j]) * torch.sign(truth[i] - truth[j])
        loss = torch.nn.functional.softplus(-margin[keep]).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        rewards = model.batch_rewards(batch)
    i, j = torch.nonzero(test)[:, 0], torch.nonzero(test)[:, 0].roll(1)
    differ = truth[i] != truth[j]
    agree = torch.sign(rewards[i] - rewards[j]) == torch.sign(truth[i] - truth[j])
    return float(agree[differ].float().mean())


@pytest.mark.parametrize("spec", [DICT_GRID, PIXEL_LAMP])
def test_the_reward_model_learns_a_reward_that_depends_on_these_spaces(spec: str) -> None:
    env = resolved(spec)
    trajectories = random_trajectories(env, 20 * HORIZON)
    probe = env.make()
    with torch.random.fork_rng():
        torch.manual_seed(0)
        model = RewardNet(probe.observation_space, probe.action_space)
    probe.close()
    assert (model.image_encoder is not None) == (spec == PIXEL_LAMP)
    # DictGrid pays for matching the colour (one-hot in the observation) with the second action
    # part; PixelLamp for switching on the lamps lit in the picture: neither is learnable
    # without reading the one-hot blocks, the 0/1 actions and the pixels.
    assert fit_to_true_reward(model, trajectories) > 0.85


@pytest.mark.parametrize("spec", [DICT_GRID, PIXEL_LAMP])
def test_ppo_trains_on_multi_discrete_and_multi_binary_actions(spec: str) -> None:
    parts = build_loop_parts(resolved(spec), LoopConfig(n_envs=2, rollout_steps=100, iterations=1))
    try:
        assert isinstance(parts.agent, PPO)
        parts.agent.learn(total_timesteps=256)
        assert parts.agent.num_timesteps >= 256
        assert len(parts.recorder.pop_completed()) >= 256 // HORIZON - 2
    finally:
        parts.close()
