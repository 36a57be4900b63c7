"""The per-env settings a run starts from: the paper's table for its five envs, and for every
other env settings inferred from the env itself and RL Baselines3 Zoo, each with where it came
from, so the trainer can print them at start (every one can be overridden by a flag or the
trainer's config file).

Inference for an env beyond the paper's:

- horizon: the env's ``max_episode_steps`` (or ``--horizon``; required when there is none);
- fragment length: 32 steps, the paper's choice for all but CliffWalking, or the horizon when
  that is shorter;
- algorithm: SAC for Box actions, PPO for Discrete, MultiDiscrete and MultiBinary ones;
- agent hyperparameters: the zoo's entry for the id (or the same env at another version),
  else SB3's defaults;
- rollout steps: the zoo's ``n_timesteps`` for the env, else `DEFAULT_ROLLOUT_STEPS`;
  iterations: the paper's 8.
- early end: "tail_reward" (`trainer.config.LoopConfig.early_end`): an episode that ends
  before the horizon ends there for the agent, which is paid the absorbed tail's learnt reward.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from trainer.envs.defaults import ENV_DEFAULTS
from trainer.envs.ref import EnvRef
from trainer.envs.spec import env_horizon
from trainer.zoo import ZooEntry, zoo_entry

DEFAULT_FRAGMENT_LENGTH = 32
DEFAULT_ROLLOUT_STEPS = 256_000
DEFAULT_ITERATIONS = 8


@dataclass(frozen=True)
class EnvSettings:
    """Where a run's per-env settings come from.

    Attributes:
        env: the env.
        name: its name on the server.
        horizon: the fixed episode length.
        defaults: the lowest layer of the trainer's configuration (`load_trainer_config`).
        origins: for each setting, a few words on where its value came from.
        zoo: the agent's settings from RL Zoo (algorithm, n_envs, hyperparameters).
        observation_space, action_space: the env's spaces, as the agent sees them.
        notes: anything the operator should know (zoo settings that are not applied).
    """

    env: EnvRef
    name: str
    horizon: int
    defaults: dict[str, Any]
    origins: dict[str, str]
    zoo: ZooEntry
    observation_space: gym.Space[Any]
    action_space: gym.Space[Any]
    notes: tuple[str, ...] = ()

    @property
    def algorithm(self) -> str:
        """ "PPO" or "SAC"."""
        return self.zoo.algorithm

    @property
    def agent_source(self) -> str:
        """Where the agent's hyperparameters come from, in words."""
        source = self.zoo.source
        return f"RL Zoo {source}" if source else "SB3 defaults (not in RL Zoo)"


def server_name(env: EnvRef) -> str:
    """The env's name on the server: its id, plus a digest of its kwargs when it has any."""
    if not env.kwargs:
        return env.id
    text = json.dumps(dict(env.kwargs), sort_keys=True)
    return f"{env.id}-{hashlib.sha256(text.encode()).hexdigest()[:8]}"


def env_settings(env: EnvRef) -> EnvSettings:
    """The paper's table for its envs, inferred settings for any other (module docstring)."""
    probe = env.make()
    try:
        observation_space, action_space = probe.observation_space, probe.action_space
    finally:
        probe.close()
    entry = zoo_entry(env.id, action_space)
    horizon = env_horizon(env)
    table = ENV_DEFAULTS.get(env.id)
    if table is not None and not env.is_generic:
        defaults: dict[str, Any] = {
            "iterations": table.iterations,
            "rollout_steps": table.rollout_steps,
            "fragment_length": table.fragment_length,
            # The env's own reward-training settings, as in the benchmark.
            "reward_training": dict(table.reward_training),
        }
        origins = {key: "the paper's table" for key in defaults}
        origins["horizon"] = "the paper's table"
    else:
        steps = entry.n_timesteps
        defaults = {
            "iterations": DEFAULT_ITERATIONS,
            "rollout_steps": steps or DEFAULT_ROLLOUT_STEPS,
            "fragment_length": min(DEFAULT_FRAGMENT_LENGTH, horizon),
        }
        origins = {
            "iterations": "the paper's 8",
            "rollout_steps": "RL Zoo n_timesteps" if steps else "default",
            "fragment_length": "inferred: 32 or the horizon",
            "horizon": "--horizon" if _given_horizon(env) else "max_episode_steps",
            "early_end": "default for envs beyond the paper's",
        }
    notes = tuple(f"RL Zoo's {key!r} for {entry.source} is not applied" for key in entry.ignored)
    return EnvSettings(
        env=env,
        name=server_name(env),
        horizon=horizon,
        defaults=defaults,
        origins=origins,
        zoo=entry,
        observation_space=observation_space,
        action_space=action_space,
        notes=notes,
    )


EARLY_END_MEANINGS = {
    "tail_reward": "the agent's episode ends at the real termination and is paid there the "
    "learnt reward of the absorbed steps left, discounted; the trajectories stay horizon long",
    "absorb": "the agent steps through the absorbing state until the horizon",
}


def early_end_line(early_end: str, origin: str) -> str:
    """The start-up line for ``early_end`` (`trainer.config.LoopConfig`)."""
    return f"  early_end {early_end} ({origin}): {EARLY_END_MEANINGS[early_end]}"


def _given_horizon(env: EnvRef) -> bool:
    try:
        registered = gym.spec(env.id).max_episode_steps
    except gym.error.Error:
        return True
    return registered != env.horizon


def describe(settings: EnvSettings, config: Any, *, given: dict[str, str]) -> list[str]:
    """Lines for the operator: each setting, its value and where it came from.

    Args:
        settings: the env's settings.
        config: the final configuration (`trainer.daemon.config.TrainerConfig`).
        given: settings set by the config file or a flag, and by which.
    """
    env = settings.env

    def origin(key: str) -> str:
        return given.get(key) or settings.origins.get(key, "default")

    lines = [
        f"env {settings.name}: gymnasium id {env.id}"
        + (f", entry point {env.entry_point}" if env.entry_point else "")
        + (f", package {env.package}" if env.package else "")
        + (f", kwargs {json.dumps(dict(env.kwargs))}" if env.kwargs else ""),
        f"  horizon {settings.horizon} ({origin('horizon')}); early termination becomes an "
        "absorbing state until the horizon"
        if env.is_generic
        else f"  horizon {settings.horizon} ({origin('horizon')})",
        *([early_end_line(config.early_end, origin("early_end"))] if env.is_generic else []),
        f"  algorithm {settings.algorithm} (from the action space), agent hyperparameters: "
        f"{settings.agent_source}"
        + (f", overridden: {sorted(config.agent)}" if config.agent else ""),
    ]
    for key in ("fragment_length", "rollout_steps", "iterations", "queries_per_iteration"):
        lines.append(f"  {key} {getattr(config, key)} ({origin(key)})")
    if env.render_path:
        lines.append(f"  clips: {env.render_path.replace('_', ' ')}")
    lines += [f"  note: {note}" for note in settings.notes]
    return lines
