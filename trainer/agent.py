"""The RL agent: SB3 SAC for Box actions, PPO for Discrete, with RL Baselines3 Zoo settings
(`trainer.zoo`), turned into constructor arguments.

The zoo's ``lin_<x>`` schedules decay from x to 0 over the zoo's whole budget, in one ``learn``
call. The loop calls ``learn`` once per iteration, and SB3 measures a schedule's progress within
each call: every phase would decay to 0 on its own, starting lower each time (1/k of x in the
k-th), so the later phases, trained on the better reward models, would barely learn. With
``planned_timesteps`` (`make_agent`) the agent measures that progress over all its phases
instead, as the zoo intends.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from trainer.replay import LearntRewardReplayBuffer
from trainer.zoo import Algorithm, default_algorithm, zoo_entry


class _PlannedProgress:
    """Schedules' progress over ``planned_timesteps`` agent steps in all, across ``learn``
    calls (module docstring); 0 (the default): over each call, as SB3 does."""

    planned_timesteps: int = 0

    def _update_current_progress_remaining(self, num_timesteps: int, total_timesteps: int) -> None:
        total = max(total_timesteps, self.planned_timesteps)
        super()._update_current_progress_remaining(num_timesteps, total)  # type: ignore[misc]


class LoopPPO(_PlannedProgress, PPO):
    """PPO whose schedules may span the loop's phases."""


class LoopSAC(_PlannedProgress, SAC):
    """SAC whose schedules may span the loop's phases."""


_ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"PPO": LoopPPO, "SAC": LoopSAC}


@dataclass(frozen=True)
class AgentSettings:
    """How to build the agent of one env.

    Attributes:
        algorithm: "PPO" or "SAC".
        policy: the SB3 policy name (the zoo's, usually "MlpPolicy").
        n_envs: parallel environments the zoo trains with.
        kwargs: constructor keyword arguments (schedules already turned into callables).
    """

    algorithm: Algorithm
    policy: str
    n_envs: int
    kwargs: dict[str, Any]


def _schedule(value: Any) -> Any:
    """The zoo's ``lin_<x>`` strings are linear decays from x to 0 over training."""
    if isinstance(value, str) and value.startswith("lin_"):
        initial = float(value[len("lin_") :])
        return lambda progress_remaining: progress_remaining * initial
    return value


def _policy_kwargs(value: Any) -> Any:
    if not isinstance(value, str):
        return value
    # The zoo writes policy_kwargs as Python source ("dict(net_arch=[64, 64])") and evaluates
    # it; these files are package data, and eval gets no builtins beyond dict and torch.nn.
    return eval(value, {"__builtins__": {}}, {"dict": dict, "nn": torch.nn})


def agent_settings(env_id: str, action_space: gym.Space) -> AgentSettings:
    """Zoo hyperparameters plus the paper's overrides for ``env_id``, ready for SB3."""
    entry = zoo_entry(env_id, action_space)
    kwargs = {k: _schedule(v) for k, v in entry.hyperparameters.items()}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = _policy_kwargs(kwargs["policy_kwargs"])
    return AgentSettings(
        algorithm=entry.algorithm, policy=entry.policy, n_envs=entry.n_envs, kwargs=kwargs
    )


def agent_class(env_id: str, action_space: gym.Space) -> type[BaseAlgorithm]:
    """The SB3 class `make_agent` builds for ``env_id`` (to load a saved agent of it)."""
    return _ALGORITHMS[default_algorithm(env_id, action_space)]


def make_agent(
    env_id: str,
    venv: VecEnv,
    *,
    seed: int,
    planned_timesteps: int = 0,
    **overrides: Any,
) -> BaseAlgorithm:
    """A fresh SB3 agent for ``venv`` with the zoo's hyperparameters for ``env_id``.

    Args:
        env_id: picks the algorithm and hyperparameters (leopard id or zoo key).
        venv: the (reward-wrapped) vectorised environment to learn on.
        seed: seeds the agent's networks and sampling.
        planned_timesteps: the agent steps of all the ``learn`` calls it will get; schedules
            decay over them (module docstring). 0: over each call.
        **overrides: constructor arguments that replace the zoo's (e.g. ``device="cpu"``).
    """
    settings = agent_settings(env_id, venv.action_space)
    kwargs = {"verbose": 0, "device": "cpu", **settings.kwargs, **overrides}
    policy = settings.policy
    if policy == "MlpPolicy" and _large_image(venv.observation_space):
        policy = "CnnPolicy"
    algorithm = _ALGORITHMS[settings.algorithm]
    if issubclass(algorithm, OffPolicyAlgorithm):
        # Its stored rewards are relabelled after each reward-model update (`trainer.replay`).
        kwargs.setdefault("replay_buffer_class", LearntRewardReplayBuffer)
    agent = algorithm(policy, venv, seed=seed, **kwargs)
    agent.planned_timesteps = planned_timesteps  # type: ignore[attr-defined]  # saved with it
    return agent


def agent_discount(agent: BaseAlgorithm) -> float:
    """The discount factor ``agent`` learns with (SB3 keeps it on PPO and SAC alike)."""
    if not isinstance(agent, OnPolicyAlgorithm | OffPolicyAlgorithm):
        raise TypeError(f"{type(agent).__name__} has no discount factor")
    return float(agent.gamma)


# SB3's CnnPolicy (NatureCNN) needs images of at least 36x36 pixels; smaller ones stay with the
# MLP, which sees the pixels scaled to [0, 1].
_SMALLEST_CNN_IMAGE = 36


def _large_image(space: gym.Space) -> bool:
    from stable_baselines3.common.preprocessing import is_image_space

    return (
        is_image_space(space, check_channels=True) and min(space.shape[:2]) >= _SMALLEST_CNN_IMAGE  # type: ignore[index]
    )
