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

``cpu`` (HalfCheetah-v4, Ant-v4) is ``reduced`` with demonstrators scaled to a 2-core machine
(`_cpu`), for a whole MuJoCo sweep in about two hours; ``paper`` stays the paper's, for a GPU
machine (``leopard bench --device cuda``).

An env beyond the paper's has one preset, ``inferred`` (`inferred_preset`): the settings the
trainer infers for it (README "Teach your own environment"), 256 preferences, 4 demonstrations
and 4 seeds at most.

``paper-literal`` (CliffWalking) follows the paper's text wherever it speaks, where ``paper``
keeps three settings this project chose after seeing runs fail (README, issue 21): one
``beta = 1`` for every feedback source (``paper`` has 0.1 for demonstrations), a goal the agent
may leave (the text: "+5 reward per timestep spent there"; ``paper`` makes it absorbing), and
demonstrators trained by the paper's procedure without selecting for optimality: for as many
steps as a run has (``rollout_steps``, ours: the text gives none; ``paper``: 300k, chosen so
every demonstration is optimal), the paper's ``n_selected`` (4 positive, 8 negative) of 6 and 8
agents (ours). They keep the env's tabular PPO demonstrator (ours, not the paper's): with the
learner's MLP agent, the first attempt's 6 positive demonstrators all settled at -250 without
ever reaching the goal, leaving nothing to demonstrate.

``imperfect-demos`` (CliffWalking) is ``paper-literal`` with positive demonstrations well below
optimal, as people's are: demonstrators trained for 80k steps instead of a run's 256k, whose
latest 64 training episodes each still wander or fall, and of those only the episodes returning
300 to 900 (optimal: about 1170). The 80k steps were chosen by training two such agents for 20k,
40k and 80k steps and counting their latest episodes in that range (0, 0, and 6-9 of 64), before
any bench job of this preset ran; the range is the issue's (ours).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pydantic import Field, model_validator

from trainer.config import PositiveInt, RewardTrainingConfig, StrictConfig, parse_config
from trainer.envs.defaults import ENV_DEFAULTS, DemoDefaults, env_defaults
from trainer.envs.ref import EnvRef


class Budget(StrictConfig):
    """Everything one (method, seed) job needs to know about its budget.

    Attributes:
        horizon: fixed episode length in env steps.
        fragment_length: length of the fragments compared in preferences.
        rollout_steps: env steps over the whole run (Algorithm 1 spends
            ``rollout_steps // (iterations + 1)`` per iteration, the first on random rollouts).
        iterations: reward-model / agent alternations.
        max_prefs: preferences a preferences-only run gets over all iterations.
        max_demos: demonstrations a demonstrations-only run gets.
    """

    horizon: PositiveInt
    fragment_length: PositiveInt
    rollout_steps: PositiveInt
    iterations: PositiveInt = 8
    max_prefs: PositiveInt = 128
    max_demos: PositiveInt = 4

    @model_validator(mode="after")
    def _fits(self) -> Budget:
        if self.fragment_length > self.horizon:
            raise ValueError(
                f"fragment_length {self.fragment_length} exceeds the horizon {self.horizon}"
            )
        if self.steps_per_iteration < self.horizon:
            raise ValueError(
                f"rollout_steps {self.rollout_steps} gives {self.steps_per_iteration} steps per "
                f"iteration, less than one episode of {self.horizon}"
            )
        return self

    @property
    def steps_per_iteration(self) -> int:
        """Algorithm 1's ``floor(n_rollout_steps / (n_iters + 1))``."""
        return self.rollout_steps // (self.iterations + 1)

    @property
    def agent_timesteps(self) -> int:
        """The agent's steps over all its phases (the random first phase is not its)."""
        return self.iterations * self.steps_per_iteration


class Preset(StrictConfig):
    """A named budget for one env and how many seeds to run it with.

    Attributes:
        env_kwargs: keyword arguments of the env (a variant of it).
        reward_training: reward-training settings over the env's own (``--reward-training``
            goes over these).
        demonstrators: per polarity, `DemoDefaults` fields replacing the env's demonstrator
            table.
    """

    name: str
    env_id: str
    budget: Budget
    seeds: PositiveInt
    env_kwargs: dict[str, Any] = Field(default_factory=dict)
    reward_training: dict[str, Any] = Field(default_factory=dict)
    demonstrators: dict[str, DemoDefaults] = Field(default_factory=dict)

    def job_settings(self, env: EnvRef, flags: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The fields of a `trainer.bench.runner.Job` that this preset fixes for ``env``, with
        ``flags`` (``--reward-training``) over its reward-training settings: one place, so the
        bench and the diagnostics in ``benchmarks/`` build the same job."""
        return {
            "reward_training_overrides": tuple((self.reward_training | dict(flags or {})).items()),
            "env_kwargs": tuple(self.env_kwargs.items()),
            "env_source": tuple(
                (key, value) for key, value in env.to_dict().items() if key not in ("id", "kwargs")
            ),
            "demonstrators": tuple(
                (polarity, table.model_dump()) for polarity, table in self.demonstrators.items()
            ),
        }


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
        rollout_steps=defaults.rollout_steps,
        iterations=defaults.iterations,
        max_prefs=max_prefs,
        max_demos=max_demos,
    )


def _build() -> dict[tuple[str, str], Preset]:
    presets: dict[tuple[str, str], Preset] = {}
    for env_id in MAX_FEEDBACK:
        budget = _paper_budget(env_id)
        seeds = env_defaults(env_id).seeds
        presets[env_id, "paper"] = Preset(name="paper", env_id=env_id, budget=budget, seeds=seeds)
        reduced = budget.model_copy(update={"rollout_steps": _REDUCED_STEPS[env_id]})
        presets[env_id, "reduced"] = Preset(name="reduced", env_id=env_id, budget=reduced, seeds=4)
    cliff = "leopard/CliffWalking-v0"
    smoke = Budget(
        horizon=250,
        fragment_length=16,
        rollout_steps=3_072,
        iterations=2,
        max_prefs=8,
        max_demos=2,
    )
    presets[cliff, "smoke"] = Preset(name="smoke", env_id=cliff, budget=smoke, seeds=2)
    presets[cliff, "paper-literal"] = _paper_literal_cliff_walking(presets[cliff, "paper"])
    presets[cliff, "imperfect-demos"] = _imperfect_demos(presets[cliff, "paper-literal"])
    for env_id in ("leopard/HalfCheetah-v4", "leopard/Ant-v4"):
        presets[env_id, "cpu"] = _cpu(presets[env_id, "reduced"])
    return presets


def _cpu(reduced: Preset) -> Preset:
    """A MuJoCo sweep of 6 methods x 4 seeds in about two hours on 2 cores (SAC at ~75-95
    steps/s per core): the reduced budget, with demonstrators scaled to it (ours: 2 agents
    each, 60k steps for positive, 20k for negative demonstrations, instead of the zoo's 1M)."""
    demonstrators = {
        "positive": DemoDefaults(n_selected=2, n_agents=2, training_steps=60_000),
        "negative": DemoDefaults(n_selected=2, n_agents=2, training_steps=20_000),
    }
    return reduced.model_copy(update={"name": "cpu", "demonstrators": demonstrators})


def _paper_literal_cliff_walking(paper: Preset) -> Preset:
    steps = paper.budget.rollout_steps
    # The demonstrators keep the env's tabular agent: with the learner's MLP agent all 6
    # positive demonstrators of a first attempt settled at -250 (none reached the goal).
    agent = dict(env_defaults(paper.env_id).demo_positive.agent)
    return paper.model_copy(
        update={
            "name": "paper-literal",
            "env_kwargs": {"absorbing_goal": False},
            "reward_training": {"beta_demonstrations": 1.0, "beta_preferences": 1.0},
            "demonstrators": {
                "positive": DemoDefaults(
                    n_selected=4, n_agents=6, training_steps=steps, agent=agent
                ),
                "negative": DemoDefaults(
                    n_selected=8, n_agents=8, training_steps=steps, agent=agent
                ),
            },
        }
    )


IMPERFECT_RETURNS = (300.0, 900.0)  # positive demonstrations' true returns (optimal ~1170)
IMPERFECT_TRAINING_STEPS = 80_000  # demonstrators still wander or fall now and then


def _imperfect_demos(literal: Preset) -> Preset:
    positive = literal.demonstrators["positive"].model_copy(
        update={
            "training_steps": IMPERFECT_TRAINING_STEPS,
            "keep_per_agent": 64,
            "return_range": IMPERFECT_RETURNS,
        }
    )
    demonstrators = literal.demonstrators | {"positive": positive}
    return literal.model_copy(update={"name": "imperfect-demos", "demonstrators": demonstrators})


PRESETS: dict[tuple[str, str], Preset] = _build()


INFERRED = "inferred"  # the one preset of an env beyond the paper's
INFERRED_MAX_FEEDBACK = (256, 4)  # max prefs, max demos (ours)
INFERRED_SEEDS = 4


def inferred_preset(env: EnvRef) -> Preset:
    """The budget of an env beyond the paper's: its inferred settings (`trainer.env_settings`:
    horizon, fragment length, rollout steps, 8 iterations), 256 preferences and 4
    demonstrations at most (ours), 4 seeds."""
    from trainer.env_settings import env_settings

    settings = env_settings(env)
    max_prefs, max_demos = INFERRED_MAX_FEEDBACK
    budget = Budget(
        horizon=settings.horizon,
        fragment_length=settings.defaults["fragment_length"],
        rollout_steps=settings.defaults["rollout_steps"],
        iterations=settings.defaults["iterations"],
        max_prefs=max_prefs,
        max_demos=max_demos,
    )
    return Preset(
        name=INFERRED,
        env_id=env.id,
        budget=budget,
        seeds=INFERRED_SEEDS,
        env_kwargs=dict(env.kwargs),
    )


def get_preset(env_id: str, name: str = "paper") -> Preset:
    """The preset ``name`` for ``env_id``; unknown pairs raise ValueError listing known ones."""
    try:
        return PRESETS[env_id, name]
    except KeyError:
        known = sorted(f"{e} {n}" for e, n in PRESETS)
        raise ValueError(f"no preset {name!r} for env {env_id!r}; known: {known}") from None


def with_overrides(budget: Budget, **overrides: int | None) -> Budget:
    """The budget with every override that is not None applied (CLI budget flags).

    Raises:
        ConfigError: naming an unknown or invalid setting.
    """
    given = {key: value for key, value in overrides.items() if value is not None}
    return parse_config(Budget, budget.model_dump() | given, where="budget")


def bench_reward_training(env_id: str, overrides: Mapping[str, Any]) -> RewardTrainingConfig:
    """The reward-training settings every method of ``env_id`` shares: the defaults, then the
    env's own (`EnvDefaults.reward_training`), then ``overrides`` (``--reward-training``).

    Raises:
        ConfigError: naming an unknown or invalid setting.
    """
    table = ENV_DEFAULTS.get(env_id)
    values = {**(table.reward_training if table else {}), **overrides}
    return parse_config(RewardTrainingConfig, values, where="--reward-training")
