"""TrainRewardModel (paper App. B.1): AdamW steps on independent batches until convergence.

An ensemble is trained in the same steps: each member on its own bootstrap of the feedback
(`trainer.dataset.Bootstrap`, drawn once per fit), all members in one forward pass; the loss
watched by the stopping rule is the members' mean loss.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import islice
from typing import Literal

import numpy as np
import torch

from trainer.config import RewardTrainingConfig
from trainer.dataset import Bootstrap, FeedbackDataset, batch_sizes, sample_batch
from trainer.interrupt import StopRequested
from trainer.leopard_loss import LeopardLoss, LossFactory
from trainer.reward_net import RewardNet

StopReason = Literal["converged", "max_epochs", "no_feedback"]


@dataclass(frozen=True)
class RewardTrainingResult:
    """What one call of `train_reward_model` did.

    Attributes:
        losses: the training loss after each step.
        stop_reason: "converged" (App. B.1.2 rule), "max_epochs" (the hard cap) or
            "no_feedback" (nothing to learn from; no step taken).
        max_steps: the hard cap that applied (0 without feedback).
    """

    losses: tuple[float, ...]
    stop_reason: StopReason
    max_steps: int

    @property
    def steps(self) -> int:
        """Number of gradient steps taken."""
        return len(self.losses)


class ConvergenceRule:
    """Stop once the loss changed by at most ``tolerance`` x the previous loss, ``patience``
    times in a row (App. B.1.2).

    The paper states the rule per step but leaves open which "training loss" it watches. On
    single minibatch losses (``window=1``, the literal reading and the default) a step that
    moves the loss by less than 10% is common, so the rule often fires after ``patience + 1``
    steps. With ``window > 1`` the watched loss is the mean minibatch loss over ``window``
    consecutive steps (one value per window): the rule then asks whether a whole window of
    training still changed the fit by 10%.
    """

    def __init__(self, *, tolerance: float = 0.1, patience: int = 3, window: int = 1) -> None:
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.tolerance = tolerance
        self.patience = patience
        self.window = window
        self._previous: float | None = None
        self._streak = 0
        self._pending: list[float] = []

    def update(self, loss: float) -> bool:
        """Record a step's loss; True when training should stop."""
        self._pending.append(loss)
        if len(self._pending) < self.window:
            return False
        current = sum(self._pending) / len(self._pending)
        self._pending = []
        if self._previous is not None:
            small = abs(current - self._previous) <= self.tolerance * abs(self._previous)
            self._streak = self._streak + 1 if small else 0
        self._previous = current
        return self._streak >= self.patience


def max_steps(dataset: FeedbackDataset, config: RewardTrainingConfig) -> int:
    """The hard cap: ``max_epochs_smallest`` epochs of the smallest non-empty source."""
    sizes = {name: n for name, n in dataset.source_sizes().items() if n > 0}
    if not sizes:
        return 0
    smallest = min(sizes, key=lambda name: sizes[name])
    steps_per_epoch = math.ceil(sizes[smallest] / batch_sizes(config)[smallest])
    return config.max_epochs_smallest * steps_per_epoch


def has_relations(dataset: FeedbackDataset) -> bool:
    """Whether the dataset states any order at all."""
    demos = len(dataset.positives) + len(dataset.negatives)
    related_demos = demos > 0 and (len(dataset.agent) + demos > 1)
    return related_demos or bool(dataset.strict_preferences)


def gradient_steps(
    model: RewardNet,
    dataset: FeedbackDataset,
    rng: np.random.Generator,
    config: RewardTrainingConfig,
    loss_factory: LossFactory,
    optimizer: torch.optim.Optimizer | None,
    stop: threading.Event | None = None,
) -> Iterator[float]:
    """AdamW steps on fresh batches of ``dataset``, yielding each step's loss; the caller decides
    when to stop. The observation normaliser is first updated with the full trajectories
    (`RewardNet.normalizer_observations`); an ensemble's members each draw their bootstrap of
    ``dataset``.

    Raises:
        StopRequested: before a step, once ``stop`` is set.
        ValueError: an ensemble with a loss that cannot train members apart.
    """
    full = dataset.full_trajectories()
    if full:
        model.update_normalizer(np.concatenate([model.normalizer_observations(t) for t in full]))
    loss_fn = loss_factory(dataset, config)
    bootstrap = None
    if model.n_members > 1:
        if not getattr(loss_fn, "trains_members", False):
            raise ValueError(
                f"{type(loss_fn).__name__} trains a single reward model; an ensemble "
                f"(ensemble_size {model.n_members}) needs a loss that trains each member on its "
                "bootstrap (LEOPARD's or AILP's)"
            )
        bootstrap = Bootstrap.draw(dataset, model.n_members, rng)
    trained = [p for p in model.parameters() if p.requires_grad]  # not the fixed priors
    optimizer = optimizer or torch.optim.AdamW(
        trained, lr=config.learning_rate, weight_decay=config.weight_decay
    )
    while True:
        if stop is not None and stop.is_set():
            raise StopRequested("stopped during reward-model training")
        batch = sample_batch(dataset, config, rng)
        loss = loss_fn(model, batch if bootstrap is None else bootstrap.weigh(batch))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        yield float(loss.detach())


def train_reward_model(
    model: RewardNet,
    dataset: FeedbackDataset,
    *,
    rng: np.random.Generator,
    config: RewardTrainingConfig | None = None,
    loss_factory: LossFactory = LeopardLoss,
    optimizer: torch.optim.Optimizer | None = None,
    stop: threading.Event | None = None,
) -> RewardTrainingResult:
    """Fit ``model`` to ``dataset`` in place.

    Args:
        model: the reward model; its observation normaliser is first updated with the
            dataset's full trajectories (`RewardNet.normalizer_observations`).
        dataset: all feedback so far.
        rng: draws the batches.
        config: optimiser, batch sizes, betas, smoothness, stopping rule.
        loss_factory: the objective (default LEOPARD); baselines plug in their own.
        optimizer: pass one to keep AdamW's state across iterations; a new AdamW otherwise.
        stop: once set, training ends with `StopRequested` before the next step.

    Returns:
        The loss history and why training stopped.
    """
    config = config or RewardTrainingConfig()
    cap = max_steps(dataset, config)
    if cap == 0 or not has_relations(dataset):
        return RewardTrainingResult(losses=(), stop_reason="no_feedback", max_steps=0)
    rule = ConvergenceRule(
        tolerance=config.tolerance, patience=config.patience, window=config.convergence_window
    )
    losses: list[float] = []
    steps = gradient_steps(model, dataset, rng, config, loss_factory, optimizer, stop)
    for loss in islice(steps, cap):
        losses.append(loss)
        if rule.update(loss):
            return RewardTrainingResult(tuple(losses), "converged", cap)
    return RewardTrainingResult(tuple(losses), "max_epochs", cap)
