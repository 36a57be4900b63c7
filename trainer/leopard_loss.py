"""The LEOPARD loss on one batch: normalised RRPO NLL per data source plus smoothness.

Appendix B.1.1: each source's loss is divided by its normalising factor on the batch,
``sum_i Length(tau_i) * (number of orders where something is below tau_i)``, then the sources
are mixed with weights proportional to the same factor over the whole dataset. The agent pool
grows every iteration, so it is "in excess": its dataset factor is tied to the positive
demonstrations (to the negatives when there are no positives) -- it counts as if it held as many
trajectories as those demonstrations, at its own mean length.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from trainer.config import RewardTrainingConfig
from trainer.dataset import SOURCES, FeedbackBatch, FeedbackDataset, restrict_ranking
from trainer.reward_net import RewardNet, TransitionBatch, segment_returns
from trainer.rrpo import (
    PartialOrder,
    demonstration_orders,
    preference_orders,
    rrpo_fragment_terms,
)
from trainer.types import Trajectory

BatchLoss = Callable[[RewardNet, FeedbackBatch], torch.Tensor]
"""A loss bound to one dataset: (model, batch) -> scalar tensor to minimise."""

LossFactory = Callable[[FeedbackDataset, RewardTrainingConfig], BatchLoss]
"""Builds the loss for a dataset; swap it to train with another objective (a baseline)."""

# Items of a batch are laid out source by source in SOURCES order; the last source holds
# preference fragments, every other item is a full trajectory.
_PREFERENCES = SOURCES.index("preferences")


def smoothness_loss(rewards: torch.Tensor, segment: torch.Tensor) -> torch.Tensor:
    """Mean over items of the mean squared step-to-step change of reward (App. B.1.3).

    Args:
        rewards: ``[N]`` per-transition rewards of concatenated full trajectories.
        segment: ``[N]`` item of each transition (non-decreasing).

    Returns:
        Scalar; items with a single transition have no step-to-step change and are left out.
    """
    same_item = segment[1:] == segment[:-1]
    squared = (rewards[1:] - rewards[:-1]) ** 2 * same_item
    n_items = int(segment.max()) + 1 if len(segment) else 0
    per_item = rewards.new_zeros(n_items).index_add(0, segment[1:], squared)
    steps = torch.zeros(n_items, dtype=rewards.dtype).index_add(
        0, segment[1:], same_item.to(rewards.dtype)
    )
    has_steps = steps > 0
    if not bool(has_steps.any()):
        return rewards.sum() * 0.0
    return (per_item[has_steps] / steps[has_steps]).mean()


class LeopardLoss:
    """The loss of equation (loss) for batches of one `FeedbackDataset`.

    Args:
        dataset: all feedback of this iteration (fixes the per-source dataset weights).
        config: betas, smoothness weight, demonstration-order variant.
    """

    def __init__(self, dataset: FeedbackDataset, config: RewardTrainingConfig) -> None:
        self.dataset = dataset
        self.config = config
        # Fragments are sliced once: the slices are views, and batches draw them repeatedly.
        self._pref_items = [
            (
                p.better.slice(dataset.agent[p.better.trajectory_index]),
                p.worse.slice(dataset.agent[p.worse.trajectory_index]),
            )
            for p in dataset.strict_preferences
        ]
        self._strict = dataset.strict_preferences
        self.source_weights = self._dataset_weights()

    def _orders(
        self, batch: FeedbackBatch, first: dict[str, int], n_pref_items: int
    ) -> list[PartialOrder]:
        def span(name: str, count: int) -> list[int]:
            return list(range(first[name], first[name] + count))

        orders = demonstration_orders(
            positive=span("positive", len(batch.positive)),
            negative=span("negative", len(batch.negative)),
            agent=span("agent", len(batch.agent)),
            positive_ranking=restrict_ranking(self.dataset.positive_ranking, batch.positive),
            negative_ranking=restrict_ranking(self.dataset.negative_ranking, batch.negative),
            beta=self.config.beta_demonstrations,
            split=self.config.split_demonstrations,
        )
        # Preference items come in (better, worse) pairs.
        pairs = [
            (first["preferences"] + 2 * k + 1, first["preferences"] + 2 * k)
            for k in range(n_pref_items // 2)
        ]
        return orders + preference_orders(pairs, beta=self.config.beta_preferences)

    def _items(self, batch: FeedbackBatch) -> tuple[list[Trajectory], np.ndarray]:
        data = self.dataset
        items = [data.positives[i] for i in batch.positive]
        items += [data.negatives[i] for i in batch.negative]
        items += [data.agent[i] for i in batch.agent]
        for k in batch.preferences:
            items.extend(self._pref_items[k])
        counts = [len(batch.positive), len(batch.negative), len(batch.agent)]
        counts.append(2 * len(batch.preferences))
        return items, np.repeat(np.arange(len(SOURCES)), counts)

    def _dataset_weights(self) -> np.ndarray:
        """Per-source weights ``[4]`` from the dataset-level normalising factors."""
        data = self.dataset
        n_pos, n_neg = len(data.positives), len(data.negatives)
        # Every agent trajectory relates to the demonstrations alike, so one stands for all.
        agent_probe = [n_pos + n_neg] if data.agent else []
        orders = demonstration_orders(
            positive=list(range(n_pos)),
            negative=list(range(n_pos, n_pos + n_neg)),
            agent=agent_probe,
            positive_ranking=data.positive_ranking,
            negative_ranking=data.negative_ranking,
            beta=self.config.beta_demonstrations,
            split=self.config.split_demonstrations,
        )
        _, counts = rrpo_fragment_terms(torch.zeros(n_pos + n_neg + len(agent_probe)), orders)
        counts_np = counts.numpy()
        lengths = np.array([t.length for t in data.positives + data.negatives], dtype=np.float64)
        factors = np.zeros(len(SOURCES))
        factors[0] = float(lengths[:n_pos] @ counts_np[:n_pos])
        factors[1] = float(lengths[n_pos:] @ counts_np[n_pos : n_pos + n_neg])
        if data.agent:
            mean_length = float(np.mean([t.length for t in data.agent]))
            factors[2] = counts_np[-1] * mean_length * (n_pos or n_neg)
        factors[3] = float(sum(p.better.length for p in self._strict))
        total = factors.sum()
        return factors / total if total > 0 else factors

    def _normalised_nll(
        self, terms: torch.Tensor, factors: torch.Tensor, source: np.ndarray
    ) -> torch.Tensor:
        """Sum over sources of weight x (source's terms / source's batch factor)."""
        source_t = torch.as_tensor(source)
        nll = terms.new_zeros(())
        for s in range(len(SOURCES)):
            in_source = source_t == s
            batch_factor = float(factors[in_source].sum())
            if batch_factor > 0 and self.source_weights[s] > 0:
                nll = nll + self.source_weights[s] * terms[in_source].sum() / batch_factor
        return nll

    def __call__(self, model: RewardNet, batch: FeedbackBatch) -> torch.Tensor:
        """Scalar loss on one batch: weighted normalised NLL + smoothness."""
        items, source = self._items(batch)
        transitions = TransitionBatch.from_trajectories(items)
        rewards = model.batch_rewards(transitions)
        returns = segment_returns(rewards, transitions)
        first = {name: int(np.searchsorted(source, s)) for s, name in enumerate(SOURCES)}
        orders = self._orders(batch, first, int((source == _PREFERENCES).sum()))
        terms, counts = rrpo_fragment_terms(returns, orders)
        nll = self._normalised_nll(terms, transitions.lengths * counts, source)
        n_full = first["preferences"]
        if self.config.smoothness_weight == 0 or n_full == 0:
            return nll
        n_full_steps = int(transitions.lengths[:n_full].sum())
        smooth = smoothness_loss(rewards[:n_full_steps], transitions.segment[:n_full_steps])
        return nll + self.config.smoothness_weight * smooth
