"""The RL agent: SB3 SAC for Box actions, PPO for Discrete, with RL Baselines3 Zoo settings.

Hyperparameters are read from the ``hyperparams/*.yml`` files the ``rl_zoo3`` package ships
(not retyped), under the zoo key `trainer.envs.defaults` names for each leopard env; the paper's
overrides (LunarLander ``ent_coef=0.05``) are applied on top. The zoo has no CliffWalking entry,
so `CLIFF_WALKING_PPO` is our choice (module constant, documented there).

Zoo entries that configure the environment rather than the algorithm (``n_timesteps``,
``n_envs``, ``normalize``, ``env_wrapper``, ``frame_stack``, ...) are not constructor arguments;
`agent_settings` reports ``n_envs`` separately. ``normalize`` (VecNormalize) is not applied: none
of the zoo entries the leopard envs use set it.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from typing import Any, Literal

import gymnasium as gym
import torch
import yaml
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

import trainer.envs  # noqa: F401  (registers the leopard envs)
from trainer.envs.defaults import ENV_DEFAULTS

Algorithm = Literal["PPO", "SAC"]
_ALGORITHMS: dict[str, type[BaseAlgorithm]] = {"PPO": PPO, "SAC": SAC}

# Keys of a zoo entry that describe the environment or the training run, not the algorithm.
_NOT_ALGORITHM_KEYS = frozenset(
    {
        "n_timesteps",
        "n_envs",
        "policy",
        "normalize",
        "normalize_kwargs",
        "env_wrapper",
        "vec_env_wrapper",
        "frame_stack",
        "callback",
        "eval_callback",
    }
)

CLIFF_WALKING_PPO: dict[str, Any] = {
    # 4 envs x 256 steps = 1024 transitions per update, about 4 episodes of the fixed horizon:
    # small batches make PPO improve quickly on this tiny grid; a little entropy keeps it
    # exploring past the cliff edge. Otherwise SB3's PPO defaults.
    "n_envs": 4,
    "policy": "MlpPolicy",
    "n_steps": 256,
    "batch_size": 64,
    "n_epochs": 10,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "ent_coef": 0.01,
    "learning_rate": 3e-4,
}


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


def zoo_hyperparams(algorithm: str, env_id: str) -> dict[str, Any]:
    """The zoo's raw entry for ``env_id`` in ``rl_zoo3/hyperparams/<algorithm>.yml``.

    Args:
        algorithm: "PPO" or "SAC" (any case).
        env_id: a leopard id (mapped to its zoo key) or a zoo key itself ("LunarLander-v3").

    Raises:
        ValueError: for an unknown algorithm, or an env the zoo has no entry for.
    """
    if algorithm.upper() not in _ALGORITHMS:
        raise ValueError(f"algorithm must be one of {sorted(_ALGORITHMS)}, got {algorithm!r}")
    key = ENV_DEFAULTS[env_id].zoo_env_id if env_id in ENV_DEFAULTS else env_id
    if key is None:
        raise ValueError(f"RL Baselines3 Zoo has no {algorithm} entry for {env_id}")
    path = resources.files("rl_zoo3") / "hyperparams" / f"{algorithm.lower()}.yml"
    entries = yaml.safe_load(path.read_text())
    if key not in entries:
        raise ValueError(f"RL Baselines3 Zoo has no {algorithm} entry {key!r} (for {env_id})")
    return dict(entries[key])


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


def default_algorithm(env_id: str, action_space: gym.Space) -> Algorithm:
    """The paper's rule: SAC for continuous actions, PPO for discrete ones."""
    if env_id in ENV_DEFAULTS:
        return ENV_DEFAULTS[env_id].algorithm
    if isinstance(action_space, gym.spaces.Box):
        return "SAC"
    if isinstance(action_space, gym.spaces.Discrete):
        return "PPO"
    raise ValueError(f"no default algorithm for action space {action_space}")


def agent_settings(env_id: str, action_space: gym.Space) -> AgentSettings:
    """Zoo hyperparameters plus the paper's overrides for ``env_id``."""
    algorithm = default_algorithm(env_id, action_space)
    is_cliff = env_id in ENV_DEFAULTS and ENV_DEFAULTS[env_id].zoo_env_id is None
    raw = dict(CLIFF_WALKING_PPO) if is_cliff else zoo_hyperparams(algorithm, env_id)
    if env_id in ENV_DEFAULTS:
        raw.update(ENV_DEFAULTS[env_id].agent_overrides)
    kwargs = {k: _schedule(v) for k, v in raw.items() if k not in _NOT_ALGORITHM_KEYS}
    if "policy_kwargs" in kwargs:
        kwargs["policy_kwargs"] = _policy_kwargs(kwargs["policy_kwargs"])
    return AgentSettings(
        algorithm=algorithm,
        policy=str(raw.get("policy", "MlpPolicy")),
        n_envs=int(raw.get("n_envs", 1)),
        kwargs=kwargs,
    )


def make_agent(env_id: str, venv: VecEnv, *, seed: int, **overrides: Any) -> BaseAlgorithm:
    """A fresh SB3 agent for ``venv`` with the zoo's hyperparameters for ``env_id``.

    Args:
        env_id: picks the algorithm and hyperparameters (leopard id or zoo key).
        venv: the (reward-wrapped) vectorised environment to learn on.
        seed: seeds the agent's networks and sampling.
        **overrides: constructor arguments that replace the zoo's (e.g. ``device="cpu"``).
    """
    settings = agent_settings(env_id, venv.action_space)
    kwargs = {"verbose": 0, "device": "cpu", **settings.kwargs, **overrides}
    return _ALGORITHMS[settings.algorithm](settings.policy, venv, seed=seed, **kwargs)
