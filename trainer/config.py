"""Configuration of the reward model, its training and the LEOPARD loop, with documented defaults.

The paper leaves the reward network, learning rate, rationality coefficients, smoothness weight
and batch sizes open; the defaults below are what this project chose (README "Reward learning").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

TRANSITION_INPUTS = ("obs", "act", "next_obs")


def _positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value}")


@dataclass(frozen=True)
class RewardNetConfig:
    """The MLP ``R(s, a, s')``.

    Attributes:
        hidden_sizes: widths of the hidden layers.
        inputs: which parts of a transition the network sees, a non-empty subset of
            ``("obs", "act", "next_obs")`` (state only: ``("next_obs",)``).
        activation: hidden-layer nonlinearity.
        normalize_observations: standardise Box observations with running statistics of the
            data the model is trained on (Discrete observations are one-hot instead).
    """

    hidden_sizes: tuple[int, ...] = (64, 64)
    inputs: tuple[str, ...] = TRANSITION_INPUTS
    activation: Literal["relu", "tanh", "leaky_relu"] = "leaky_relu"
    normalize_observations: bool = True

    def __post_init__(self) -> None:
        if not self.inputs or any(name not in TRANSITION_INPUTS for name in self.inputs):
            raise ValueError(f"inputs must be a non-empty subset of {TRANSITION_INPUTS}")
        if len(set(self.inputs)) != len(self.inputs):
            raise ValueError(f"inputs repeat a name: {self.inputs}")
        if any(width < 1 for width in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be positive, got {self.hidden_sizes}")
        if self.activation not in ("relu", "tanh", "leaky_relu"):
            raise ValueError(f"unknown activation {self.activation!r}")


@dataclass(frozen=True)
class RewardTrainingConfig:
    """TrainRewardModel (paper App. B.1).

    Attributes:
        learning_rate, weight_decay: AdamW settings.
        batch_positive, batch_negative, batch_agent, batch_preferences: independent batch
            sizes per data source (demonstrations and agent trajectories are full trajectories).
        beta_demonstrations, beta_preferences: rationality of each feedback type (the
            paper gives no values; CliffWalking's benchmark uses 0.1 for demonstrations, see
            `trainer.envs.defaults.CLIFF_WALKING_REWARD_TRAINING`).
        smoothness_weight: weight of the smoothness loss (App. B.1.3).
        split_demonstrations: use the CliffWalking split of the demonstration order.
        tolerance, patience: stop once the loss changed by less than ``tolerance`` times the
            previous loss ``patience`` times in a row (App. B.1.2).
        convergence_window: the loss that rule watches is the mean minibatch loss over this
            many consecutive steps (see `trainer.reward_training.ConvergenceRule`). The default
            1 is the literal per-step reading; it usually stops after 4-12 steps. Windows of 16
            train 64-144 steps, but scored worse on CliffWalking in our trials (README).
        max_epochs_smallest: hard cap in epochs of the smallest data source.
    """

    learning_rate: float = 3e-3
    weight_decay: float = 1e-2
    batch_positive: int = 8
    batch_negative: int = 8
    batch_agent: int = 32
    batch_preferences: int = 64
    beta_demonstrations: float = 1.0
    beta_preferences: float = 1.0
    smoothness_weight: float = 1.0
    split_demonstrations: bool = False
    tolerance: float = 0.1
    patience: int = 3
    convergence_window: int = 1
    max_epochs_smallest: int = 256

    def __post_init__(self) -> None:
        for name in ("learning_rate", "beta_demonstrations", "beta_preferences", "tolerance"):
            _positive(name, getattr(self, name))
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"weight_decay must be >= 0, got {self.weight_decay}")
        if not (math.isfinite(self.smoothness_weight) and self.smoothness_weight >= 0):
            raise ValueError(f"smoothness_weight must be >= 0, got {self.smoothness_weight}")
        for name in ("batch_positive", "batch_negative", "batch_agent", "batch_preferences"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.patience < 1 or self.max_epochs_smallest < 1 or self.convergence_window < 1:
            raise ValueError("patience, convergence_window and max_epochs_smallest must be >= 1")


@dataclass(frozen=True)
class LoopConfig:
    """Algorithm 1.

    Attributes:
        env_id: a registered gymnasium id (``leopard/...`` after ``import trainer.envs``).
        total_rollout_steps: ``n_rollout-steps``, split evenly over ``n_iterations + 1`` phases
            (the first is random rollouts).
        n_preferences: ``n_prefs``, split evenly over the iterations.
        fragment_length: length of each fragment in a preference query.
        n_iterations: ``n_iters`` (8 in the paper).
        newest_fraction: chance that a fragment is drawn from the newest trajectories rather
            than from the whole pool (the bias of GetPreferences).
        n_envs: parallel environments; None takes the zoo's setting (1 when it has none).
        seed: seeds the environments and the agent.
        agent_overrides: keyword arguments for the SB3 constructor, over the zoo's.
        reward_net, reward_training: the reward model and its training.
    """

    env_id: str
    total_rollout_steps: int
    n_preferences: int
    fragment_length: int
    n_iterations: int = 8
    newest_fraction: float = 0.5
    n_envs: int | None = None
    seed: int = 0
    agent_overrides: dict[str, Any] = field(default_factory=dict)
    reward_net: RewardNetConfig = field(default_factory=RewardNetConfig)
    reward_training: RewardTrainingConfig = field(default_factory=RewardTrainingConfig)

    def __post_init__(self) -> None:
        if self.n_iterations < 1:
            raise ValueError(f"n_iterations must be >= 1, got {self.n_iterations}")
        if self.total_rollout_steps < self.n_iterations + 1:
            raise ValueError(
                f"total_rollout_steps ({self.total_rollout_steps}) must cover "
                f"n_iterations + 1 = {self.n_iterations + 1} phases"
            )
        if self.n_preferences < 0 or self.fragment_length < 1:
            raise ValueError("n_preferences must be >= 0 and fragment_length >= 1")
        if not 0.0 <= self.newest_fraction <= 1.0:
            raise ValueError(f"newest_fraction must lie in [0, 1], got {self.newest_fraction}")
        if self.n_envs is not None and self.n_envs < 1:
            raise ValueError(f"n_envs must be >= 1, got {self.n_envs}")

    @property
    def steps_per_phase(self) -> int:
        """``floor(n_rollout-steps / (n_iters + 1))``."""
        return self.total_rollout_steps // (self.n_iterations + 1)

    @property
    def preferences_per_iteration(self) -> int:
        """``floor(n_prefs / n_iters)``."""
        return self.n_preferences // self.n_iterations
