"""The paper's per-environment settings (Appendix C, Table 3, and Figures 6-7), in one place.

Everything else (trainer, demonstrations, oracle, benchmarks) reads its per-env numbers here.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Table(BaseModel):
    """A frozen table of settings; unknown keys are errors."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True)


class DemoDefaults(_Table):
    """How the demonstrators of one polarity are trained (Appendix B.2.2).

    Several agents are trained on the true reward (its negation for negative demonstrations);
    the best ``n_selected`` are kept and their latest training episodes become the pool.

    Attributes:
        n_selected: the paper's ``n_selected``: best agents whose episodes are used
            (Figures 6 and 7).
        n_agents: agents trained before the best are selected (the paper: "several"; ours).
        training_steps: environment steps each agent trains for (ours).
        agent: hyperparameters that differ from the env's agent (ours).
        keep_per_agent: latest training episodes each selected agent contributes to the pool.
        score_episodes: an agent's score is the mean signed true return of its last this many
            training episodes.
        return_range: keep only episodes whose true return lies in ``[low, high]`` (to study
            demonstrations of a given quality; None keeps all, as the paper does).
    """

    n_selected: int = Field(ge=1)
    n_agents: int = Field(ge=1)
    training_steps: int = Field(ge=1)
    agent: Mapping[str, Any] = Field(default_factory=dict)
    keep_per_agent: int = Field(default=16, ge=1)
    score_episodes: int = Field(default=10, ge=1)
    return_range: Annotated[tuple[float, float], Field(strict=False)] | None = None

    @model_validator(mode="after")
    def _consistent(self) -> DemoDefaults:
        if self.n_agents < self.n_selected:
            raise ValueError(
                f"n_agents ({self.n_agents}) must be at least n_selected ({self.n_selected})"
            )
        if self.return_range is not None and self.return_range[0] > self.return_range[1]:
            raise ValueError(f"return_range {list(self.return_range)} is empty")
        return self


class EnvDefaults(_Table):
    """Settings of one leopard environment.

    Attributes:
        env_id: the registered gymnasium id (``leopard/...``).
        horizon: fixed episode length; episodes never terminate, they truncate here.
        fragment_length: length of the fragments compared in preference queries.
        rollout_steps: ``n_rollout-steps`` of Algorithm 1 over all iterations.
        algorithm: the RL algorithm: PPO for discrete actions, SAC for continuous ones.
        zoo_env_id: the RL Baselines3 Zoo entry whose hyperparameters the agent uses (``None``:
            the zoo has none for this env, so its algorithm defaults apply).
        agent: hyperparameters that differ from the zoo's (the paper's LunarLander entropy
            bonus).
        reward_training: `trainer.config.RewardTrainingConfig` settings that differ from its
            defaults for this env (CliffWalking's split demonstration order and demonstration
            beta).
        preference_reward: ground truth the oracle compares fragments by: the true reward, or
            CliffWalking's shaped ``info["shaped_reward"]``.
        iterations: iterations of Algorithm 1.
        seeds: random seeds per configuration in the paper's experiments.
        demo_positive: how positive demonstrators are trained.
        demo_negative: how negative demonstrators are trained.
        task: what "better" means, shown to labellers above the clips.
    """

    env_id: str = Field(pattern=r"^leopard/")
    horizon: int = Field(ge=1)
    fragment_length: int = Field(ge=1)
    rollout_steps: int = Field(ge=1)
    algorithm: Literal["PPO", "SAC"]
    zoo_env_id: str | None
    demo_positive: DemoDefaults
    demo_negative: DemoDefaults
    agent: Mapping[str, Any] = Field(default_factory=dict)
    reward_training: Mapping[str, Any] = Field(default_factory=dict)
    preference_reward: Literal["true", "shaped"] = "true"
    iterations: int = Field(default=8, ge=1)
    seeds: int = Field(default=16, ge=1)
    task: str = ""

    @model_validator(mode="after")
    def _fragment_fits(self) -> EnvDefaults:
        if self.fragment_length > self.horizon:
            raise ValueError(
                f"fragment_length must lie in [1, horizon={self.horizon}], "
                f"got {self.fragment_length}"
            )
        return self

    def demo(self, polarity: Literal["positive", "negative"]) -> DemoDefaults:
        """How demonstrators of this polarity are trained."""
        if polarity == "positive":
            return self.demo_positive
        if polarity == "negative":
            return self.demo_negative
        raise ValueError(f"polarity must be 'positive' or 'negative', got {polarity!r}")


# CliffWalking's demonstrators learn from the sparse true reward with a linear (tabular) policy
# and value function over the one-hot cell: a shared hidden layer spreads "go up, away from the
# cliff" to every cell within a few updates and the agent stops exploring before it ever finds
# the goal; per-cell logits keep exploring elsewhere, and need a larger step size.
CLIFF_WALKING_DEMO_AGENT: Mapping[str, Any] = {
    "policy_kwargs": {"net_arch": []},
    "learning_rate": 3e-3,
}
# The paper's footnote: agent trajectories can be as bad as the negative demonstrations, so the
# demonstration order is split in two. beta 0.1 (ours; the paper gives no value): at beta 1 a
# 250-step demonstration outscores an agent stuck in a safe corner by ~25 nats once the goal is
# ~0.1 per step above the corner, the demonstration loss goes flat, and the agent never finds the
# goal. At 0.1 the order keeps pushing the agent's own cells down: in a 3-iteration check, 4 of 4
# runs stuck at beta 1 reached the goal (docs/results/cliffwalking/NOTES.md).
CLIFF_WALKING_REWARD_TRAINING: Mapping[str, Any] = {
    "split_demonstrations": True,
    "beta_demonstrations": 0.1,
}
_ZOO_STEPS = 1_000_000  # rl_zoo3's n_timesteps for PPO on LunarLander-v3, SAC on MuJoCo

ENV_DEFAULTS: Mapping[str, EnvDefaults] = MappingProxyType(
    {
        d.env_id: d
        for d in (
            EnvDefaults(
                env_id="leopard/CliffWalking-v0",
                task=(
                    "Walk from the bottom-left cell to the goal at the bottom right, without "
                    "stepping off the cliff along the bottom edge; reaching the goal sooner is "
                    "better."
                ),
                horizon=250,
                fragment_length=16,
                rollout_steps=256_000,
                algorithm="PPO",
                zoo_env_id=None,
                preference_reward="shaped",
                reward_training=CLIFF_WALKING_REWARD_TRAINING,
                # Positive demonstrators train until their latest attempts are optimal: once an
                # agent outscores a demonstration, "demonstrations above every agent trajectory"
                # can only hold if the goal's reward goes down, and runs fell back to -250.
                # After 40k steps the selected agents scored 844-915 (demonstrations of 1052 and
                # 521), after 120k 1070-1139, after 300k all six 1164-1166 (every demonstration
                # 1166). Falling off the cliff is learnt far sooner.
                demo_positive=DemoDefaults(
                    n_selected=4, n_agents=6, training_steps=300_000, agent=CLIFF_WALKING_DEMO_AGENT
                ),
                demo_negative=DemoDefaults(
                    n_selected=8, n_agents=8, training_steps=10_000, agent=CLIFF_WALKING_DEMO_AGENT
                ),
            ),
            EnvDefaults(
                env_id="leopard/LunarLander-v0",
                task=(
                    "Land the lander gently between the two flags, upright and without crashing; "
                    "using less fuel is better."
                ),
                horizon=250,
                fragment_length=32,
                rollout_steps=8_000_000,
                algorithm="PPO",
                zoo_env_id="LunarLander-v3",
                agent={"ent_coef": 0.05},
                demo_positive=DemoDefaults(n_selected=8, n_agents=12, training_steps=_ZOO_STEPS),
                demo_negative=DemoDefaults(n_selected=8, n_agents=12, training_steps=_ZOO_STEPS),
            ),
            EnvDefaults(
                env_id="leopard/HalfCheetah-v4",
                task=("Run forward (to the right) as fast as possible, without wasting effort."),
                horizon=1000,
                fragment_length=32,
                rollout_steps=2_000_000,
                algorithm="SAC",
                zoo_env_id="HalfCheetah-v4",
                demo_positive=DemoDefaults(n_selected=4, n_agents=8, training_steps=_ZOO_STEPS),
                demo_negative=DemoDefaults(n_selected=8, n_agents=12, training_steps=_ZOO_STEPS),
            ),
            EnvDefaults(
                env_id="leopard/HalfCheetah-v5",
                task=("Run forward (to the right) as fast as possible, without wasting effort."),
                horizon=1000,
                fragment_length=32,
                rollout_steps=2_000_000,
                algorithm="SAC",
                zoo_env_id="HalfCheetah-v4",  # the zoo has no v5 entry; same task
                demo_positive=DemoDefaults(n_selected=4, n_agents=8, training_steps=_ZOO_STEPS),
                demo_negative=DemoDefaults(n_selected=8, n_agents=12, training_steps=_ZOO_STEPS),
            ),
            EnvDefaults(
                env_id="leopard/Ant-v4",
                task=(
                    "Walk forward (to the right, away from the start) as fast as possible, staying "
                    "upright."
                ),
                horizon=1000,
                fragment_length=32,
                rollout_steps=4_000_000,
                algorithm="SAC",
                zoo_env_id="Ant-v4",
                demo_positive=DemoDefaults(n_selected=8, n_agents=12, training_steps=_ZOO_STEPS),
                demo_negative=DemoDefaults(n_selected=4, n_agents=8, training_steps=_ZOO_STEPS),
            ),
        )
    }
)

ENV_IDS: tuple[str, ...] = tuple(ENV_DEFAULTS)


def env_defaults(env_id: str) -> EnvDefaults:
    """The settings of a leopard env.

    Raises:
        ValueError: for an id that is not one of `ENV_IDS`, listing the known ids.
    """
    try:
        return ENV_DEFAULTS[env_id]
    except KeyError:
        raise ValueError(f"unknown env {env_id!r}; known envs: {', '.join(ENV_IDS)}") from None
