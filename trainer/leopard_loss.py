"""The LEOPARD loss on one batch: normalised RRPO NLL per data source plus smoothness.

Appendix B.1.1: each source's loss is divided by its normalising factor on the batch,
``sum_i Length(tau_i) * (number of orders where something is below tau_i)``, then the sources
are mixed with weights proportional to the same factor over the whole dataset. The agent pool
grows every iteration, so it is "in excess": its dataset factor is tied to the positive
demonstrations (to the negatives when there are no positives) -- it counts as if it held as many
trajectories as those demonstrations, at its own mean length.

The orders are built once per loss object, i.e. once per fit. The demonstration order(s) are
closed over slots -- one per demonstration, one shared by every agent trajectory -- and a batch
takes the rows and columns of its items' slots (`trainer.rrpo.SlotOrders`). That is exactly the
order built from the batch's items, as the definition reads:

1. Restriction commutes with closure here. The generating pairs -- negatives < agents <
   positives, negatives < positives, and each ranking's pairs (which `Ranking.pairs` states
   closed) -- are already transitive, over the dataset and over any subset of it: nothing sits
   above a positive but ranked positives, nothing below a negative but ranked negatives, and
   every chain through the tiers is stated directly. The split variant's two orders (agents <
   positives plus the positive ranking; negatives < positives plus the negative ranking) are
   transitive alike. A subset's generators are the dataset's restricted to it (restricting a
   ranking keeps its tiers in order), so closing the batch's pairs gives the restriction of the
   dataset's closed order.
2. One slot stands for all agent trajectories: each relates to every demonstration alike and to
   no other agent trajectory, which is what a slot's copies are (`SlotOrders`). With
   ``agent_below_positives_until`` a second slot stands for the recent ones, which relate to
   the negatives only.

The masks take ``m (P + N + 2)^2`` bytes for ``P`` positive and ``N`` negative demonstrations
(``m`` = 1, or 2 when split), whatever the size of the agent pool; a batch's slice of them is
``[m, b, b]`` over its ``b`` full trajectories, as before. Its preference orders are one stacked
group of constant masks.

An ensemble (`RewardNet.n_members` K > 1) is one loss per member, all from one forward pass:
the terms are ``[K, n]``, a member weighs each item by its bootstrap multiplicity
(`trainer.dataset.Bootstrap`, carried by the batch), and the loss is the members' mean (their
parameters are disjoint, so each member follows its own gradient).
``tests/trainer/test_rrpo.py`` checks the masks against orders built from random batches,
``tests/trainer/test_leopard_loss.py`` the loss and its gradient.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from trainer.config import RewardTrainingConfig
from trainer.dataset import SOURCES, FeedbackBatch, FeedbackDataset
from trainer.reward_net import RewardNet, TransitionBatch, segment_returns
from trainer.rrpo import (
    OrderGroup,
    SlotOrders,
    adjacent_pair_orders,
    demonstration_orders,
    rrpo_member_terms,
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
        rewards: ``[N]`` per-transition rewards of concatenated full trajectories, or
            ``[K, N]`` for K ensemble members.
        segment: ``[N]`` item of each transition (non-decreasing).

    Returns:
        Scalar (``[K]`` for members); items with a single transition have no step-to-step
        change and are left out.
    """
    segment = segment.to(rewards.device)
    same_item = segment[1:] == segment[:-1]
    squared = (rewards[..., 1:] - rewards[..., :-1]) ** 2 * same_item
    n_items = int(segment.max()) + 1 if len(segment) else 0
    per_item = rewards.new_zeros((*rewards.shape[:-1], n_items))
    per_item = per_item.index_add(-1, segment[1:], squared)
    steps = rewards.new_zeros(n_items).index_add(0, segment[1:], same_item.to(rewards.dtype))
    has_steps = steps > 0
    if not bool(has_steps.any()):
        return rewards.sum(dim=-1) * 0.0
    return (per_item[..., has_steps] / steps[has_steps]).mean(dim=-1)


class LeopardLoss:
    """The loss of equation (loss) for batches of one `FeedbackDataset`.

    Args:
        dataset: all feedback of this iteration (fixes the per-source dataset weights).
        config: betas, smoothness weight, demonstration-order variant.
    """

    trains_members = True  # one loss per ensemble member, weighted by its bootstrap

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
        self._recent = dataset.recent_agent(config.agent_below_positives_until)  # [A] bool
        self._demo_orders = self._closed_demonstration_orders()
        self.source_weights = self._dataset_weights()

    def _closed_demonstration_orders(self) -> SlotOrders:
        """The demonstration order(s) over slots: positives ``0..P-1``, negatives
        ``P..P+N-1``, and, when there are agent trajectories, slot ``P+N`` for those below the
        positives and ``P+N+1`` for the recent ones that are not
        (``agent_below_positives_until``; by default none is recent)."""
        data = self.dataset
        n_pos, n_neg = len(data.positives), len(data.negatives)
        agent_slots = [n_pos + n_neg, n_pos + n_neg + 1] if data.agent else []
        orders = demonstration_orders(
            positive=list(range(n_pos)),
            negative=list(range(n_pos, n_pos + n_neg)),
            agent=agent_slots[:1],
            recent_agent=agent_slots[1:],
            positive_ranking=data.positive_ranking,
            negative_ranking=data.negative_ranking,
            beta=self.config.beta_demonstrations,
            split=self.config.split_demonstrations,
        )
        return SlotOrders.from_orders(orders, n_pos + n_neg + len(agent_slots))

    def _orders(self, batch: FeedbackBatch, n_full: int, n_pref_items: int) -> list[OrderGroup]:
        """The batch's orders: items ``0..n_full-1`` are full trajectories, then preference
        fragments in (better, worse) pairs."""
        n_pos, n_neg = len(self.dataset.positives), len(self.dataset.negatives)
        agent_slots = n_pos + n_neg + self._recent[batch.agent].astype(np.int64)
        slots = np.concatenate([batch.positive, n_pos + batch.negative, agent_slots])
        groups = []
        if n_full and len(self._demo_orders.beta):
            groups.append(self._demo_orders.restrict(torch.as_tensor(slots, dtype=torch.int64)))
        if n_pref_items:
            beta = self.config.beta_preferences
            groups.append(adjacent_pair_orders(n_full, n_pref_items // 2, beta=beta))
        return groups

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
        # Agent trajectories of one slot relate to the demonstrations alike: its count stands
        # for each of them.
        counts = self._demo_orders.counts().numpy()
        lengths = np.array([t.length for t in data.positives + data.negatives], dtype=np.float64)
        factors = np.zeros(len(SOURCES))
        factors[0] = float(lengths[:n_pos] @ counts[:n_pos])
        factors[1] = float(lengths[n_pos:] @ counts[n_pos : n_pos + n_neg])
        if data.agent:
            mean_length = float(np.mean([t.length for t in data.agent]))
            per_trajectory = np.mean(counts[n_pos + n_neg + self._recent.astype(np.int64)])
            factors[2] = per_trajectory * mean_length * (n_pos or n_neg)
        factors[3] = float(sum(p.better.length for p in self._strict))
        total = factors.sum()
        return factors / total if total > 0 else factors

    def _normalised_nll(
        self, terms: torch.Tensor, factors: torch.Tensor, source: np.ndarray
    ) -> torch.Tensor:
        """Per member ``[K]``: sum over sources of weight x (source's terms / source's batch
        factor); ``terms [K, n]`` and ``factors`` (``[n]``, or ``[K, n]`` bootstrap-weighted)."""
        source_t = torch.as_tensor(source, device=terms.device)
        nll = terms.new_zeros(terms.shape[0])
        for s in range(len(SOURCES)):
            in_source = source_t == s
            if self.source_weights[s] == 0:
                continue
            source_terms = terms[:, in_source].sum(dim=-1)
            if factors.ndim == 1:
                batch_factor = float(factors[in_source].sum())
                if batch_factor > 0:
                    nll = nll + self.source_weights[s] * source_terms / batch_factor
                continue
            member_factor = factors[:, in_source].sum(dim=-1).to(terms.dtype)
            # A member none of whose drawn items of this source is in its bootstrap skips it.
            share = source_terms / member_factor.clamp(min=1e-12)
            nll = nll + self.source_weights[s] * torch.where(member_factor > 0, share, 0.0)
        return nll

    def _item_weights(self, batch: FeedbackBatch, device: torch.device) -> torch.Tensor | None:
        """``[K, n]`` bootstrap multiplicities of the batch's items (both fragments of a
        preference take its multiplicity), or None without a bootstrap."""
        weights = batch.member_weights
        if weights is None:
            return None
        parts = [weights["positive"], weights["negative"], weights["agent"]]
        parts.append(np.repeat(weights["preferences"], 2, axis=1))
        return torch.as_tensor(np.concatenate(parts, axis=1), device=device)

    def __call__(self, model: RewardNet, batch: FeedbackBatch) -> torch.Tensor:
        """Scalar loss on one batch: weighted normalised NLL + smoothness (for an ensemble,
        the mean over members of each member's loss)."""
        items, source = self._items(batch)
        transitions = TransitionBatch.from_trajectories(items)
        rewards = model.batch_member_rewards(transitions)  # [K, N]
        returns = segment_returns(rewards, transitions)
        n_full = int(np.searchsorted(source, _PREFERENCES))
        orders = self._orders(batch, n_full, len(source) - n_full)
        terms, counts = rrpo_member_terms(returns, orders)
        factors = transitions.lengths.to(counts.device) * counts
        weights = self._item_weights(batch, terms.device)
        if weights is not None:
            terms, factors = terms * weights.to(terms.dtype), factors * weights
        nll = self._normalised_nll(terms, factors, source)
        if self.config.smoothness_weight == 0 or n_full == 0:
            return nll.mean()
        n_full_steps = int(transitions.lengths[:n_full].sum())
        smooth = smoothness_loss(rewards[:, :n_full_steps], transitions.segment[:n_full_steps])
        return (nll + self.config.smoothness_weight * smooth).mean()
