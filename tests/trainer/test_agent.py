"""Agents: hyperparameters read from the files rl_zoo3 ships, and the paper's overrides."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import gymnasium as gym
import pytest
import yaml
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm

from trainer.agent import agent_class, agent_settings, make_agent
from trainer.envs.ref import EnvRef
from trainer.parts import seeded_vec_env
from trainer.zoo import CLIFF_WALKING_PPO, zoo_hyperparams


def _zoo_file(algorithm: str) -> dict:
    path = resources.files("rl_zoo3") / "hyperparams" / f"{algorithm}.yml"
    return yaml.safe_load(path.read_text())


def test_zoo_entries_come_from_the_shipped_files() -> None:
    assert zoo_hyperparams("PPO", "LunarLander-v3") == _zoo_file("ppo")["LunarLander-v3"]
    assert zoo_hyperparams("sac", "leopard/HalfCheetah-v4") == _zoo_file("sac")["HalfCheetah-v4"]


def test_lunar_lander_uses_the_zoo_with_the_papers_entropy_bonus() -> None:
    settings = agent_settings("leopard/LunarLander-v0", gym.spaces.Discrete(4))
    zoo = _zoo_file("ppo")["LunarLander-v3"]
    assert settings.algorithm == "PPO"
    assert settings.n_envs == zoo["n_envs"]
    assert settings.kwargs["ent_coef"] == 0.05 != zoo["ent_coef"]
    assert settings.kwargs["n_steps"] == zoo["n_steps"]
    assert "n_timesteps" not in settings.kwargs and "policy" not in settings.kwargs


def test_mujoco_envs_use_sac_and_cliff_walking_our_ppo() -> None:
    box = gym.spaces.Box(-1, 1, (6,))
    cheetah = agent_settings("leopard/HalfCheetah-v5", box)
    assert cheetah.algorithm == "SAC"
    assert (
        cheetah.kwargs["learning_starts"] == _zoo_file("sac")["HalfCheetah-v4"]["learning_starts"]
    )
    cliff = agent_settings("leopard/CliffWalking-v0", gym.spaces.Discrete(4))
    assert cliff.algorithm == "PPO" and cliff.n_envs == CLIFF_WALKING_PPO["n_envs"]


def test_linear_schedules_become_callables() -> None:
    settings = agent_settings("CartPole-v1", gym.spaces.Discrete(2))
    schedule = settings.kwargs["learning_rate"]
    assert schedule(1.0) == pytest.approx(0.001) and schedule(0.5) == pytest.approx(0.0005)


def test_unknown_entries_raise_clearly() -> None:
    with pytest.raises(ValueError, match="no PPO entry for leopard/CliffWalking-v0"):
        zoo_hyperparams("PPO", "leopard/CliffWalking-v0")
    with pytest.raises(ValueError, match="no SAC entry 'Nope-v0'"):
        zoo_hyperparams("SAC", "Nope-v0")
    with pytest.raises(ValueError, match="algorithm must be one of"):
        zoo_hyperparams("DQN", "CartPole-v1")


def test_make_agent_builds_the_right_algorithm() -> None:
    cliff = make_agent(
        "leopard/CliffWalking-v0", seeded_vec_env(EnvRef("leopard/CliffWalking-v0"), 2, 0), seed=0
    )
    assert isinstance(cliff, PPO) and cliff.n_steps == CLIFF_WALKING_PPO["n_steps"]
    pendulum = make_agent(
        "Pendulum-v1", seeded_vec_env(EnvRef("Pendulum-v1"), 1, 0), seed=0, buffer_size=100
    )
    assert isinstance(pendulum, SAC) and pendulum.buffer_size == 100


def _learning_rate(agent: BaseAlgorithm) -> float:
    return float(agent.policy.optimizer.param_groups[0]["lr"])


def test_planned_schedules_decay_once_over_all_phases(tmp_path: Path) -> None:
    """The loop calls learn() once per phase; the zoo's lin_0.001 must decay over all of them,
    not restart each call and reach 0 at the end of every phase."""
    venv = seeded_vec_env(EnvRef("CartPole-v1"), 8, 0)
    phase = 512  # two PPO rollouts of 8 envs x 32 steps
    planned = make_agent("CartPole-v1", venv, seed=0, planned_timesteps=4 * phase)
    per_call = make_agent("CartPole-v1", seeded_vec_env(EnvRef("CartPole-v1"), 8, 0), seed=0)
    for k in (1, 2):
        planned.learn(phase, reset_num_timesteps=False)
        per_call.learn(phase, reset_num_timesteps=False)
        # The last update of phase k ran at progress 1 - k/4 of the plan.
        assert _learning_rate(planned) == pytest.approx(0.001 * (1 - k / 4))
        assert _learning_rate(per_call) == 0.0  # SB3 alone: each call decays to 0
    planned.save(tmp_path / "agent.zip")  # a resumed run keeps its plan
    resumed = agent_class("CartPole-v1", venv.action_space).load(tmp_path / "agent.zip", env=venv)
    resumed.learn(phase, reset_num_timesteps=False)
    assert _learning_rate(resumed) == pytest.approx(0.001 * (1 - 3 / 4))
