"""RL Baselines3 Zoo's hyperparameters for an env, read without importing torch or SB3.

Hyperparameters are read from the ``hyperparams/*.yml`` files the ``rl_zoo3`` package ships
(not retyped), under the zoo key `trainer.envs.defaults` names for each leopard env; the paper's
overrides (LunarLander ``ent_coef=0.05``) are applied on top. The zoo has no CliffWalking entry,
so `CLIFF_WALKING_PPO` is our choice (module constant, documented there).

Zoo entries that configure the environment rather than the algorithm (``n_timesteps``,
``n_envs``, ``normalize``, ``env_wrapper``, ``frame_stack``, ...) are not constructor arguments;
`zoo_entry` reports ``n_envs`` separately. ``normalize`` (VecNormalize) is not applied: none
of the zoo entries the leopard envs use set it.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
import yaml

import trainer.envs  # noqa: F401  (registers the leopard envs)
from trainer.envs.defaults import ENV_DEFAULTS

Algorithm = Literal["PPO", "SAC"]
ALGORITHMS: tuple[Algorithm, ...] = ("PPO", "SAC")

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

# Of those, the ones that change what the agent sees; leaving them out is reported.
_IGNORED_KEYS = frozenset(
    {"normalize", "normalize_kwargs", "env_wrapper", "vec_env_wrapper", "frame_stack", "callback"}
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


def _zoo_entries(algorithm: str) -> dict[str, Any]:
    path = _zoo_directory() / "hyperparams" / f"{algorithm.lower()}.yml"
    return dict(yaml.safe_load(path.read_text()))


def zoo_key(algorithm: str, env_id: str) -> str | None:
    """The zoo entry for an env beyond the paper's: its id, else the same env at its newest
    other version the zoo has (``Hopper-v5`` -> ``Hopper-v4``), else None."""
    entries = _zoo_entries(algorithm)
    if env_id in entries:
        return env_id
    name = env_id.rsplit("-v", 1)[0]
    versions = [key for key in entries if key.rsplit("-v", 1)[0] == name and "-v" in key]
    return max(versions, key=lambda key: int(key.rsplit("-v", 1)[1]), default=None)


def zoo_hyperparams(algorithm: str, env_id: str) -> dict[str, Any]:
    """The zoo's raw entry for ``env_id`` in ``rl_zoo3/hyperparams/<algorithm>.yml``.

    Args:
        algorithm: "PPO" or "SAC" (any case).
        env_id: a leopard id (mapped to its zoo key) or a zoo key itself ("LunarLander-v3").

    Raises:
        ValueError: for an unknown algorithm, or an env the zoo has no entry for.
    """
    if algorithm.upper() not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {list(ALGORITHMS)}, got {algorithm!r}")
    key = ENV_DEFAULTS[env_id].zoo_env_id if env_id in ENV_DEFAULTS else env_id
    if key is None:
        raise ValueError(f"RL Baselines3 Zoo has no {algorithm} entry for {env_id}")
    entries = _zoo_entries(algorithm)
    if key not in entries:
        raise ValueError(f"RL Baselines3 Zoo has no {algorithm} entry {key!r} (for {env_id})")
    return dict(entries[key])


def _zoo_directory() -> Path:
    """Where rl_zoo3 is installed, found without importing it: its ``__init__`` loads torch and
    SB3 (seconds), and the trainer reads these files in its start-up checks."""
    spec = importlib.util.find_spec("rl_zoo3")
    if spec is None or not spec.submodule_search_locations:
        raise ValueError("rl_zoo3 is not installed; pip install rl_zoo3")
    return Path(next(iter(spec.submodule_search_locations)))


def default_algorithm(env_id: str, action_space: gym.Space) -> Algorithm:
    """The paper's rule: SAC for continuous actions, PPO for discrete ones (Discrete,
    MultiDiscrete, MultiBinary)."""
    if env_id in ENV_DEFAULTS:
        return ENV_DEFAULTS[env_id].algorithm
    if isinstance(action_space, gym.spaces.Box):
        return "SAC"
    if isinstance(
        action_space, gym.spaces.Discrete | gym.spaces.MultiDiscrete | gym.spaces.MultiBinary
    ):
        return "PPO"
    raise ValueError(f"no default algorithm for action space {action_space}")


@dataclass(frozen=True)
class ZooEntry:
    """The agent settings of one env, as plain data.

    Attributes:
        algorithm: "PPO" or "SAC".
        policy: the SB3 policy name (the zoo's, usually "MlpPolicy").
        n_envs: parallel environments the zoo trains with.
        hyperparameters: constructor keyword arguments as the zoo writes them (schedules as
            ``lin_<x>`` strings, ``policy_kwargs`` as Python source).
        source: the zoo key they come from; None: SB3's defaults (the zoo has no entry).
        n_timesteps: the zoo's training budget for the env, if it has one.
        ignored: zoo settings of the env that are not applied (``normalize``, wrappers).
    """

    algorithm: Algorithm
    policy: str
    n_envs: int
    hyperparameters: dict[str, Any]
    source: str | None = None
    n_timesteps: int | None = None
    ignored: tuple[str, ...] = ()


def zoo_entry(env_id: str, action_space: gym.Space) -> ZooEntry:
    """Zoo hyperparameters plus the paper's overrides for ``env_id``; for an env beyond the
    paper's that the zoo has no entry for, SB3's defaults."""
    algorithm = default_algorithm(env_id, action_space)
    if env_id in ENV_DEFAULTS:
        is_cliff = ENV_DEFAULTS[env_id].zoo_env_id is None
        raw = dict(CLIFF_WALKING_PPO) if is_cliff else zoo_hyperparams(algorithm, env_id)
        raw.update(ENV_DEFAULTS[env_id].agent)
        source = ENV_DEFAULTS[env_id].zoo_env_id
    else:
        source = zoo_key(algorithm, env_id)
        raw = zoo_hyperparams(algorithm, source) if source else {}
    steps = raw.get("n_timesteps")
    return ZooEntry(
        algorithm=algorithm,
        policy=str(raw.get("policy", "MlpPolicy")),
        n_envs=int(raw.get("n_envs", 1)),
        hyperparameters={k: v for k, v in raw.items() if k not in _NOT_ALGORITHM_KEYS},
        source=source,
        n_timesteps=None if steps is None else int(steps),
        ignored=tuple(k for k in sorted(raw) if k in _IGNORED_KEYS and raw[k]),
    )
