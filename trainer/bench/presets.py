"""Benchmark budgets per environment: the paper's, a reduced one for 2-core machines, a smoke one.

``paper`` is the paper's Table 1 (horizon, fragment length, rollout steps), 8 iterations and 16
seeds, with the feedback maxima of Section 4.1 (the single-type amounts; mixes take equal
shares, see `trainer.bench.methods`):

=================  =======  ========  ============  =========  =========
env                horizon  fragment  rollout steps  max prefs  max demos
=================  =======  ========  ============  =========  =========
CliffWalking-v0    250      16        256k          128        4
LunarLander-v0     250      32        8M            512        8
HalfCheetah-v4/v5  1000     32        2M            512        8
Ant-v4             1000     32        4M            1024       8
=================  =======  ========  ============  =========  =========

``reduced`` keeps every paper setting except the rollout steps (about 1/4 for CliffWalking,
1/20 for LunarLander, 1/40-1/80 for the MuJoCo envs, whose SAC runs at ~100 steps/s per CPU core)
and the seed count (4), so that one method finishes in well under an hour on 2 cores.
``smoke`` (CliffWalking only) is for tests: 2 iterations of 1024 steps (one PPO update of 4
envs x 256 steps) and a handful of feedback.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from trainer.config import RewardTrainingConfig
from trainer.envs.defaults import env_defaults


@dataclass(frozen=True)
class Budget:
    """Everything one (method, seed) job needs to know about its budget.

    Attributes:
        horizon: fixed episode length in env steps.
        fragment_length: length of the fragments compared in preferences.
        total_rollout_steps: env steps over the whole run (Algorithm 1 spends
            ``total // (n_iterations + 1)`` per iteration, the first on random rollouts).
        n_iterations: reward-model / agent alternations.
        max_prefs: preferences a preferences-only run gets over all iterations.
        max_demos: demonstrations a demonstrations-only run gets.
    """

    horizon: int
    fragment_length: int
    total_rollout_steps: int
    n_iterations: int = 8
    max_prefs: int = 128
    max_demos: int = 4

    def __post_init__(self) -> None:
        for name in ("horizon", "fragment_length", "n_iterations", "max_prefs", "max_demos"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.fragment_length > self.horizon:
            raise ValueError(
                f"fragment_length {self.fragment_length} exceeds the horizon {self.horizon}"
            )
        if self.steps_per_iteration < self.horizon:
            raise ValueError(
                f"total_rollout_steps {self.total_rollout_steps} gives "
                f"{self.steps_per_iteration} steps per iteration, less than one episode of "
                f"{self.horizon}"
            )

    @property
    def steps_per_iteration(self) -> int:
        """Algorithm 1's ``floor(n_rollout_steps / (n_iters + 1))``."""
        return self.total_rollout_steps // (self.n_iterations + 1)


@dataclass(frozen=True)
class Preset:
    """A named budget for one env and how many seeds to run it with."""

    name: str
    env_id: str
    budget: Budget
    seeds: int

    def __post_init__(self) -> None:
        if self.seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {self.seeds}")


# Section 4.1's single-type feedback maxima (the mixed setting gets half of each, as the paper's
# figures state: CliffWalking n_demos=2, n_prefs=64; HalfCheetah and LunarLander 4 and 256; Ant
# 4 and 512).
MAX_FEEDBACK: dict[str, tuple[int, int]] = {
    "leopard/CliffWalking-v0": (128, 4),
    "leopard/LunarLander-v0": (512, 8),
    "leopard/HalfCheetah-v4": (512, 8),
    "leopard/HalfCheetah-v5": (512, 8),
    "leopard/Ant-v4": (1024, 8),
}
_REDUCED_STEPS = {
    "leopard/CliffWalking-v0": 64_000,
    "leopard/LunarLander-v0": 400_000,
    "leopard/HalfCheetah-v4": 45_000,
    "leopard/HalfCheetah-v5": 45_000,
    "leopard/Ant-v4": 54_000,
}


def _paper_budget(env_id: str) -> Budget:
    defaults = env_defaults(env_id)  # Table 1 lives in trainer.envs.defaults
    max_prefs, max_demos = MAX_FEEDBACK[env_id]
    return Budget(
        horizon=defaults.horizon,
        fragment_length=defaults.fragment_length,
        total_rollout_steps=defaults.total_rollout_steps,
        n_iterations=defaults.n_iterations,
        max_prefs=max_prefs,
        max_demos=max_demos,
    )


def _build() -> dict[tuple[str, str], Preset]:
    presets: dict[tuple[str, str], Preset] = {}
    for env_id in MAX_FEEDBACK:
        budget = _paper_budget(env_id)
        presets[env_id, "paper"] = Preset("paper", env_id, budget, env_defaults(env_id).n_seeds)
        reduced = dataclasses.replace(budget, total_rollout_steps=_REDUCED_STEPS[env_id])
        presets[env_id, "reduced"] = Preset("reduced", env_id, reduced, seeds=4)
    cliff = "leopard/CliffWalking-v0"
    smoke = Budget(250, 16, 3_072, n_iterations=2, max_prefs=8, max_demos=2)
    presets[cliff, "smoke"] = Preset("smoke", cliff, smoke, seeds=2)
    return presets


PRESETS: dict[tuple[str, str], Preset] = _build()


def get_preset(env_id: str, name: str = "paper") -> Preset:
    """The preset ``name`` for ``env_id``; unknown pairs raise ValueError listing known ones."""
    try:
        return PRESETS[env_id, name]
    except KeyError:
        known = sorted(f"{e} {n}" for e, n in PRESETS)
        raise ValueError(f"no preset {name!r} for env {env_id!r}; known: {known}") from None


def with_overrides(budget: Budget, **overrides: int | None) -> Budget:
    """The budget with every override that is not None applied (CLI budget flags)."""
    given = {key: value for key, value in overrides.items() if value is not None}
    unknown = sorted(set(given) - {f.name for f in dataclasses.fields(Budget)})
    if unknown:
        raise ValueError(f"unknown budget settings {unknown}")
    return dataclasses.replace(budget, **given)


def bench_reward_training(env_id: str, **overrides: Any) -> RewardTrainingConfig:
    """The reward-training settings every method of ``env_id`` shares: the defaults, then the
    env's own overrides (`EnvDefaults.reward_training_overrides`), then ``overrides`` (whose
    keys `parse_reward_training` has checked)."""
    return RewardTrainingConfig(**{**env_defaults(env_id).reward_training_overrides, **overrides})


def _coerce(key: str, text: str, default: Any) -> Any:
    if isinstance(default, bool):
        if text.lower() in ("true", "1", "yes"):
            return True
        if text.lower() in ("false", "0", "no"):
            return False
        raise ValueError(f"{key} takes true or false, got {text!r}")
    kind = "an integer" if isinstance(default, int) else "a number"
    try:
        return type(default)(text)
    except ValueError:
        raise ValueError(f"{key} takes {kind}, got {text!r}") from None


def parse_reward_training(specs: Iterable[str]) -> tuple[tuple[str, Any], ...]:
    """``KEY=VALUE`` strings (``--reward-training``) as typed overrides of
    `RewardTrainingConfig`, in the order given; a repeated key keeps its last value."""
    defaults = {f.name: f.default for f in dataclasses.fields(RewardTrainingConfig)}
    parsed: dict[str, Any] = {}
    for spec in specs:
        key, sep, text = spec.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ValueError(f"--reward-training takes KEY=VALUE, got {spec!r}")
        if key not in defaults:
            raise ValueError(
                f"unknown reward-training setting {key!r}; known: {', '.join(defaults)}"
            )
        parsed[key] = _coerce(key, text.strip(), defaults[key])
    return tuple(parsed.items())
