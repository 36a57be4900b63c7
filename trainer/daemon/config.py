"""The daemon's configuration: a TOML or YAML file, then command-line flags on top.

File layout (every table and key optional; unknown ones are errors that name them)::

    seed = 0
    iterations = 8                # n_iters of Algorithm 1
    rollout_steps = 256000        # n_rollout_steps, split over iterations + 1
    queries_per_iteration = 32    # preference queries created per iteration
    fragment_length = 16
    newest_bias = 0.5             # probability a fragment comes from the newest rollouts

    [wait]                        # when to stop waiting for people
    mode = "answers"              # "answers": at least min_answers new answers; "schedule"
    min_answers = 16
    interval_seconds = 600.0      # "schedule": proceed this long after the queries went out
    poll_seconds = 2.0            # sleep between two polls of the feedback feed

    [retry]                       # backoff while the server is away (trainer.daemon.retry)
    initial = 0.5
    maximum = 30.0

    [reward_model]                # trainer.config.RewardNetConfig (hidden_sizes, inputs, ...)
    [reward_training]             # trainer.config.RewardTrainingConfig (learning_rate, ...)
    [agent]                       # SB3 hyperparameter overrides on top of RL Zoo's

Defaults for the budget come from the paper's per-env table (`trainer.envs.defaults`).
"""

from __future__ import annotations

import tomllib
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

from trainer.config import LoopConfig, RewardNetConfig, RewardTrainingConfig
from trainer.daemon.retry import RetryPolicy

T = TypeVar("T")


class ConfigError(ValueError):
    """The configuration is unusable; the message names the file, key and problem."""


@dataclass(frozen=True)
class WaitPolicy:
    """When an iteration stops waiting for people and trains on what it has.

    Attributes:
        mode: ``"answers"`` waits for at least ``min_answers`` answers since the last pull;
            ``"schedule"`` waits ``interval_seconds`` after the iteration's queries went out.
        min_answers: K of the ``"answers"`` mode.
        interval_seconds: the period of the ``"schedule"`` mode.
        poll_seconds: sleep between polls of the feedback feed (the daemon never spins).
    """

    mode: Literal["answers", "schedule"] = "answers"
    min_answers: int = 16
    interval_seconds: float = 600.0
    poll_seconds: float = 2.0

    def __post_init__(self) -> None:
        if self.mode not in ("answers", "schedule"):
            raise ValueError(f"wait mode must be 'answers' or 'schedule', got {self.mode!r}")
        if self.min_answers < 0:
            raise ValueError(f"min_answers must be >= 0, got {self.min_answers}")
        if self.interval_seconds < 0:
            raise ValueError(f"interval_seconds must be >= 0, got {self.interval_seconds}")
        if not self.poll_seconds > 0:
            raise ValueError(f"poll_seconds must be > 0, got {self.poll_seconds}")


@dataclass(frozen=True)
class DaemonConfig:
    """Everything that shapes one run of the daemon.

    Attributes:
        seed: seeds the agent, the environments and the daemon's Generator.
        iterations: n_iters of Algorithm 1.
        rollout_steps: n_rollout_steps of Algorithm 1, split evenly over iterations + 1.
        queries_per_iteration: preference queries created on the server per iteration.
        fragment_length: transitions per queried fragment.
        newest_bias: probability that a queried fragment is drawn from the newest rollouts.
        n_envs: parallel environments; None takes RL Zoo's setting.
        wait: when to stop waiting for answers.
        retry: backoff while the server is away.
        reward_model: the reward network.
        reward_training: TrainRewardModel's optimiser, batches, betas and stopping condition.
        agent: SB3 hyperparameter overrides (over RL Zoo's and the env's own).
    """

    seed: int = 0
    iterations: int = 8
    rollout_steps: int = 256_000
    queries_per_iteration: int = 32
    fragment_length: int = 16
    newest_bias: float = 0.5
    n_envs: int | None = None
    wait: WaitPolicy = field(default_factory=WaitPolicy)
    retry: RetryPolicy = field(default_factory=RetryPolicy)
    reward_model: RewardNetConfig = field(default_factory=RewardNetConfig)
    reward_training: RewardTrainingConfig = field(default_factory=RewardTrainingConfig)
    agent: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("iterations", "queries_per_iteration", "fragment_length"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.n_envs is not None and self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs}")
        if self.rollout_steps < self.iterations + 1:
            raise ValueError(
                f"rollout_steps ({self.rollout_steps}) must be at least iterations + 1 "
                f"({self.iterations + 1}): every iteration rolls out"
            )
        if not 0.0 <= self.newest_bias <= 1.0:
            raise ValueError(f"newest_bias must lie in [0, 1], got {self.newest_bias}")

    @property
    def steps_per_iteration(self) -> int:
        """Rollout steps per iteration: floor(n_rollout_steps / (n_iters + 1))."""
        return self.rollout_steps // (self.iterations + 1)

    def loop_config(self, env_id: str) -> LoopConfig:
        """The core loop's configuration for this run (Algorithm 1's inputs)."""
        return LoopConfig(
            env_id=env_id,
            total_rollout_steps=self.rollout_steps,
            n_preferences=self.queries_per_iteration * self.iterations,
            fragment_length=self.fragment_length,
            n_iterations=self.iterations,
            newest_fraction=self.newest_bias,
            n_envs=self.n_envs,
            seed=self.seed,
            agent_overrides=dict(self.agent),
            reward_net=self.reward_model,
            reward_training=self.reward_training,
        )


_NESTED: dict[str, type] = {
    "wait": WaitPolicy,
    "retry": RetryPolicy,
    "reward_model": RewardNetConfig,
    "reward_training": RewardTrainingConfig,
}


def _check_type(name: str, value: Any, hint: Any, where: str) -> None:
    # Only scalar fields are checked: a wrong type there would otherwise fail later with an
    # unhelpful comparison error instead of naming the key.
    if hint is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise ConfigError(f"{where}: {name} must be an integer, got {value!r}")
    if hint is float and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise ConfigError(f"{where}: {name} must be a number, got {value!r}")
    if hint is str and not isinstance(value, str):
        raise ConfigError(f"{where}: {name} must be a string, got {value!r}")


def _build(cls: type[T], values: Mapping[str, Any], where: str) -> T:
    hints = typing.get_type_hints(cls)
    unknown = sorted(set(values) - set(hints))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known keys are {sorted(hints)}")
    kwargs = dict(values)
    for name, value in values.items():
        nested = _NESTED.get(name) if cls is DaemonConfig else None
        if nested is not None:
            if not isinstance(value, Mapping):
                raise ConfigError(f"{where}: [{name}] must be a table")
            kwargs[name] = _build(nested, value, f"{where} [{name}]")
        elif hints[name] == Mapping[str, Any] and not isinstance(value, Mapping):
            raise ConfigError(f"{where}: [{name}] must be a table")
        elif typing.get_origin(hints[name]) is tuple and isinstance(value, list):
            kwargs[name] = tuple(value)  # TOML and YAML only have lists
        else:
            _check_type(name, value, hints[name], where)
    try:
        return cls(**kwargs)
    except ValueError as error:
        raise ConfigError(f"{where}: {error}") from error


def read_config_file(path: Path) -> dict[str, Any]:
    """Parse a TOML (``.toml``) or YAML (``.yaml``/``.yml``) file into a mapping."""
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    text = path.read_text()
    try:
        if path.suffix == ".toml":
            data: Any = tomllib.loads(text)
        elif path.suffix in (".yaml", ".yml"):
            data = yaml.safe_load(text) or {}
        else:
            raise ConfigError(f"config file {path}: use a .toml, .yaml or .yml file")
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as error:
        first_line = str(error).splitlines()[0]
        raise ConfigError(f"config file {path} is not valid: {first_line}") from error
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: the top level must be a table of keys")
    return data


def load_config(
    path: Path | None,
    *,
    defaults: Mapping[str, Any] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> DaemonConfig:
    """Build the configuration: defaults, then the file, then command-line overrides.

    Args:
        path: the config file, or None.
        defaults: per-env defaults, lowest precedence; a table here (``reward_training``) is
            merged key by key with the file's table of that name.
        overrides: flags given on the command line (None values are ignored); ``min_answers``,
            ``wait_mode``, ``interval_seconds`` and ``poll_seconds`` go into ``[wait]``.

    Raises:
        ConfigError: naming the file or flag and the problem.
    """
    values: dict[str, Any] = dict(defaults or {})
    where = "defaults"
    if path is not None:
        for key, value in read_config_file(path).items():
            default = values.get(key)
            if isinstance(default, Mapping) and isinstance(value, Mapping):
                value = {**default, **value}
            values[key] = value
        where = f"config file {path}"
    wait = values.get("wait", {})
    if not isinstance(wait, Mapping):
        raise ConfigError(f"{where}: [wait] must be a table")
    wait = dict(wait)
    for flag, value in (overrides or {}).items():
        if value is None:
            continue
        if flag in ("min_answers", "interval_seconds", "poll_seconds"):
            wait[flag] = value
        elif flag == "wait_mode":
            wait["mode"] = value
        else:
            values[flag] = value
    if wait:
        values["wait"] = wait
    return _build(DaemonConfig, values, where)
