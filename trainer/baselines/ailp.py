"""AILP's demonstration and preference losses (Taranovic et al., ICLR 2023).

AILP reads the reward model's per-transition output ``f(s, a, s')`` as the logit of a
discriminator ``D = sigmoid(f)``, whose optimum estimates a log density ratio between "good"
and "bad" transition distributions:

- demonstration loss: the adversarial-imitation discriminator loss, demonstration transitions
  labelled 1 and agent transitions labelled 0;
- preference loss: the same density-ratio classifier with the preferred fragment's transitions
  labelled 1 and the rejected fragment's labelled 0 ("equal" pairs give both the label 0.5).

As the LEOPARD paper's footnote says, only these losses are kept: AILP's initial state-entropy
maximisation of the policy and its maximum-entropy query selection are left out, and the agent
is trained by the same SB3 algorithms as LEOPARD so that only the loss differs.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch
import torch.nn.functional as F

from trainer.config import RewardTrainingConfig
from trainer.dataset import FeedbackBatch, FeedbackDataset
from trainer.reward_net import RewardNet, TransitionBatch


def _check_steps(name: str, tensor: torch.Tensor, ndim: int) -> None:
    if tensor.ndim not in (ndim, ndim + 1) or tensor.numel() == 0:
        expected = "[n]" if ndim == 1 else "[N, L]"
        raise ValueError(
            f"{name} must be non-empty of shape {expected} (or [K, ...] for K ensemble "
            f"members), got {list(tensor.shape)}"
        )


def _mean(values: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    """Mean over the last axis, each entry counted ``weights`` times (None: once); 0 for a
    member that counts none."""
    if weights is None:
        return values.mean(dim=-1)
    weights = weights.to(device=values.device, dtype=values.dtype)  # weights come from numpy
    total = weights.sum(dim=-1)
    weighted = (values * weights).sum(dim=-1) / total.clamp(min=1e-12)
    return torch.where(total > 0, weighted, 0.0)


def ailp_demonstration_loss(
    demo_step_rewards: torch.Tensor,
    agent_step_rewards: torch.Tensor,
    demo_weights: torch.Tensor | None = None,
    agent_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Discriminator loss separating demonstration transitions from agent transitions.

    Args:
        demo_step_rewards: ``[M]`` reward-model outputs (logits) on demonstration transitions,
            or ``[K, M]``: each of K ensemble members'.
        agent_step_rewards: ``[A]`` (or ``[K, A]``) outputs on agent transitions.
        demo_weights, agent_weights: how many times each transition counts (an ensemble
            member's bootstrap), shaped like the outputs; None: once each.

    Returns:
        ``mean(softplus(-f_demo)) + mean(softplus(f_agent))``, each class averaged on its own
        as in GAIL's expectation form: a scalar, or ``[K]`` for K members.
    """
    _check_steps("demo_step_rewards", demo_step_rewards, 1)
    _check_steps("agent_step_rewards", agent_step_rewards, 1)
    demo_term = _mean(F.softplus(-demo_step_rewards), demo_weights)
    return demo_term + _mean(F.softplus(agent_step_rewards), agent_weights)


def ailp_preference_loss(
    step_rewards_a: torch.Tensor,
    step_rewards_b: torch.Tensor,
    prob_a: torch.Tensor,
    pair_weights: torch.Tensor | None = None,
) -> torch.Tensor:
    """Density-ratio classifier loss on the transitions of compared fragments.

    Args:
        step_rewards_a: ``[N, L]`` per-step outputs on each first fragment, or ``[K, N, L]``
            for K ensemble members.
        step_rewards_b: the same on each second fragment.
        prob_a: ``[N]`` probability that the first fragment is preferred (1, 0 or 0.5).
        pair_weights: ``[N]`` (or ``[K, N]``) how many times each pair counts; None: once.

    Returns:
        The mean over all ``2 N L`` transitions of the binary cross-entropy, where fragment
        ``a``'s steps carry label ``prob_a`` and fragment ``b``'s carry ``1 - prob_a``: a
        scalar, or ``[K]`` for K members.
    """
    _check_steps("step_rewards_a", step_rewards_a, 2)
    _check_steps("step_rewards_b", step_rewards_b, 2)
    if step_rewards_a.shape != step_rewards_b.shape or prob_a.shape != step_rewards_a.shape[-2:-1]:
        shapes = [list(t.shape) for t in (step_rewards_a, step_rewards_b, prob_a)]
        raise ValueError(f"expected shapes [N, L], [N, L], [N]; got {shapes}")
    labels_a = prob_a.to(step_rewards_a.dtype)[:, None].expand_as(step_rewards_a)
    # Per pair, the mean over its steps: fragments of one query share a length, so the mean
    # over pairs is the mean over transitions.
    loss_a = F.binary_cross_entropy_with_logits(step_rewards_a, labels_a, reduction="none")
    loss_b = F.binary_cross_entropy_with_logits(step_rewards_b, 1.0 - labels_a, reduction="none")
    return 0.5 * _mean((loss_a + loss_b).mean(dim=-1), pair_weights)


class AilpLoss:
    """AILP's objective as a `trainer.leopard_loss.LossFactory`.

    The demonstration loss (positive demonstrations vs the batch's agent trajectories) and the
    preference loss are summed with equal weight; a term whose data the dataset lacks is left
    out, so the same class serves the demonstrations-only setting. For an ensemble (not in
    AILP's paper), each member's loss weighs the batch's items by its bootstrap, and the
    members' losses are averaged, as LEOPARD's are.

    Args:
        dataset: the iteration's feedback.
        config: unused beyond the factory signature (AILP has no rationality coefficient).
    """

    trains_members = True  # one loss per ensemble member, weighted by its bootstrap

    def __init__(self, dataset: FeedbackDataset, config: RewardTrainingConfig) -> None:
        del config
        self.dataset = dataset
        self._strict = dataset.strict_preferences

    def __call__(self, model: RewardNet, batch: FeedbackBatch) -> torch.Tensor:
        """Demonstration loss + preference loss on one batch (the mean over members)."""
        data = self.dataset
        weights = batch.member_weights
        terms = []
        if len(batch.positive) and len(batch.agent):
            demos = TransitionBatch.from_trajectories([data.positives[i] for i in batch.positive])
            agents = TransitionBatch.from_trajectories([data.agent[i] for i in batch.agent])
            terms.append(
                ailp_demonstration_loss(
                    model.batch_member_rewards(demos),
                    model.batch_member_rewards(agents),
                    _step_weights(weights, "positive", demos),
                    _step_weights(weights, "agent", agents),
                )
            )
        if len(batch.preferences):
            chosen = [self._strict[k] for k in batch.preferences]
            better = [p.better.slice(data.agent[p.better.trajectory_index]) for p in chosen]
            worse = [p.worse.slice(data.agent[p.worse.trajectory_index]) for p in chosen]
            shape = (model.n_members, len(chosen), -1)  # fragments of a query share a length
            rewards_a = model.batch_member_rewards(TransitionBatch.from_trajectories(better))
            rewards_b = model.batch_member_rewards(TransitionBatch.from_trajectories(worse))
            pair_weights = None if weights is None else torch.as_tensor(weights["preferences"])
            terms.append(
                ailp_preference_loss(
                    rewards_a.reshape(shape),
                    rewards_b.reshape(shape),
                    rewards_a.new_ones(len(chosen)),
                    pair_weights,
                )
            )
        if not terms:
            raise ValueError(
                "AILP needs positive demonstrations with agent trajectories, or "
                "preferences, and the batch holds neither"
            )
        return torch.stack(terms).sum(dim=0).mean()


def _step_weights(
    weights: Mapping[str, np.ndarray] | None, source: str, transitions: TransitionBatch
) -> torch.Tensor | None:
    """``[K, steps]``: each item's bootstrap multiplicity on each of its transitions."""
    if weights is None:
        return None
    return torch.as_tensor(weights[source])[:, transitions.segment]
