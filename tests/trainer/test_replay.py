"""SAC's stored rewards follow the newest reward model: after `relabel` every transition in the
replay buffer carries what the reward wrapper would pay for it under the new model, absorbed
tails included (real envs and SAC; the expected rewards come from replaying the same actions
through a fresh wrapper)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from oracle.synthetic import SyntheticFeedback
from trainer.agent import make_agent
from trainer.config import LoopConfig
from trainer.envs.generic import absorbing_action
from trainer.envs.resolve import resolve_env
from trainer.loop import LeopardLoop
from trainer.parts import build_loop_parts, seeded_vec_env
from trainer.replay import LearntRewardReplayBuffer, relabel
from trainer.reward_net import RewardNet
from trainer.reward_wrapper import LearntRewardVecEnv, agent_reward_scale, learnt_rewards
from trainer.rollout import RecordTrajectories
from trainer.types import Trajectory

DISCOUNT = 0.99


class _ActionLog(VecEnvWrapper):
    """Keeps every action the env was stepped with."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.actions: list[np.ndarray] = []

    def reset(self) -> VecEnvObs:
        return self.venv.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self.actions.append(np.array(actions, copy=True))
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()


def _reward_model(env_id: str, seed: int) -> RewardNet:
    env = resolve_env(env_id)
    probe = env.make()
    absorbing = absorbing_action(probe.action_space) if env.is_generic else None
    torch.manual_seed(seed)
    model = RewardNet(probe.observation_space, probe.action_space, absorbing_action=absorbing)
    probe.close()
    return model


def _chain(env_id: str, model: RewardNet) -> tuple[_ActionLog, LearntRewardVecEnv]:
    """Seed 0's env, ending early for envs beyond the paper's, its actions logged, paid by
    ``model``."""
    env = resolve_env(env_id)
    log = _ActionLog(RecordTrajectories(seeded_vec_env(env, 1, 0, early_end="tail_reward")))
    return log, LearntRewardVecEnv(log, model, discount=DISCOUNT)


def _paid(env_id: str, model: RewardNet, actions: list[np.ndarray]) -> np.ndarray:
    """What ``model``'s wrapper pays, step by step, for ``actions`` from seed 0's start."""
    _, venv = _chain(env_id, model)
    venv.reset()
    paid = [venv.step(action)[1][0] for action in actions]
    venv.close()
    return np.array(paid, dtype=np.float32)


def _random_sac(
    env_id: str, model: RewardNet, steps: int
) -> tuple[OffPolicyAlgorithm, list[np.ndarray]]:
    """SAC acting at random (no update yet) for ``steps`` steps, paid by ``model``; the agent
    and the actions the env saw."""
    log, venv = _chain(env_id, model)
    agent = make_agent(env_id, venv, seed=0, learning_starts=10 * steps)
    assert isinstance(agent, OffPolicyAlgorithm)
    agent.learn(steps)
    return agent, log.actions


@pytest.mark.parametrize(
    ("env_id", "steps"),
    [
        ("Pendulum-v1", 400),  # actions in [-2, 2]: SB3 stores them scaled to [-1, 1]
        ("LunarLanderContinuous-v3", 300),  # random thrust crashes: terminal steps with tails
    ],
)
def test_relabelled_rewards_are_what_the_new_model_pays(env_id: str, steps: int) -> None:
    old, new = _reward_model(env_id, 0), _reward_model(env_id, 1)
    agent, actions = _random_sac(env_id, old, steps)
    buffer = agent.replay_buffer
    assert isinstance(buffer, LearntRewardReplayBuffer)
    stored = buffer.rewards[:steps, 0].copy()
    np.testing.assert_allclose(stored, _paid(env_id, old, actions), rtol=1e-5, atol=1e-6)

    assert relabel(agent, new, DISCOUNT) == steps

    expected = _paid(env_id, new, actions)
    np.testing.assert_allclose(buffer.rewards[:steps, 0], expected, rtol=1e-5, atol=1e-6)
    assert not np.allclose(buffer.rewards[:steps, 0], stored)
    if env_id.startswith("LunarLander"):
        assert buffer.absorbed_steps[:steps].sum() > 0  # the tails were exercised


@pytest.mark.parametrize("agent_reward_std", [None, 2.0])
def test_the_loop_trains_sac_on_the_current_models_rewards(agent_reward_std: float | None) -> None:
    config = LoopConfig(
        seed=0,
        iterations=2,
        rollout_steps=1200,  # 400 random steps, then two agent phases of 400
        n_envs=1,
        queries_per_iteration=4,
        fragment_length=16,
        agent={"learning_starts": 100, "batch_size": 32},
        agent_reward_std=agent_reward_std,
    )
    parts = build_loop_parts(resolve_env("Pendulum-v1"), config)
    loop = LeopardLoop(
        config, SyntheticFeedback(rng=np.random.default_rng(0)), parts, rng=np.random.default_rng(0)
    )
    reports = loop.run()
    parts.close()
    assert isinstance(parts.agent, OffPolicyAlgorithm)
    buffer = parts.agent.replay_buffer
    assert isinstance(buffer, LearntRewardReplayBuffer)
    assert buffer.pos == 800
    actions = parts.agent.policy.unscale_action(buffer.actions[:800, 0])
    with torch.no_grad():
        current = parts.reward_model(
            torch.as_tensor(buffer.observations[:800, 0]),
            torch.as_tensor(actions),
            torch.as_tensor(buffer.next_observations[:800, 0]),
        ).numpy()
    scale = 1.0
    if agent_reward_std is not None:
        # The last factor is set on the first iteration's rollouts, by the final model.
        newest = [t for t, i in zip(loop.pool, loop.state.pool_iterations, strict=True) if i == 1]
        spread = np.concatenate([learnt_rewards(parts.reward_model, t) for t in newest]).std()
        scale = agent_reward_std / spread
        assert scale != pytest.approx(1.0, abs=0.05)
    assert reports[-1].reward_scale == pytest.approx(scale, rel=1e-5)
    # The first phase's steps were paid by the first model and relabelled before the second;
    # the second's were paid by the wrapper: both at the last factor.
    np.testing.assert_allclose(buffer.rewards[:800, 0], scale * current, rtol=1e-5, atol=1e-6)


def test_agent_reward_scale_sets_the_spread_and_leaves_a_flat_reward_alone() -> None:
    model = _reward_model("Pendulum-v1", 0)
    env = resolve_env("Pendulum-v1").make()
    env.action_space.seed(0)
    observations = [env.reset(seed=0)[0]]
    actions = []
    for _ in range(50):
        action = env.action_space.sample()
        actions.append(action)
        observations.append(env.step(action)[0])
    env.close()
    trajectory = Trajectory(observations=np.array(observations), actions=np.array(actions))
    scale = agent_reward_scale(model, [trajectory], 0.5)
    assert (scale * learnt_rewards(model, trajectory)).std() == pytest.approx(0.5, rel=1e-5)
    flat = RewardNet(env.observation_space, env.action_space)
    for parameter in flat.parameters():
        torch.nn.init.zeros_(parameter)
    assert agent_reward_scale(flat, [trajectory], 0.5) == 1.0
    assert agent_reward_scale(model, [], 0.5) == 1.0
