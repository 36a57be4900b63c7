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

import torch
import torch.nn.functional as F

from trainer.config import RewardTrainingConfig
from trainer.dataset import FeedbackBatch, FeedbackDataset
from trainer.reward_net import RewardNet, TransitionBatch


def _check_steps(name: str, tensor: torch.Tensor, ndim: int) -> None:
    if tensor.ndim != ndim or tensor.numel() == 0:
        expected = "[n]" if ndim == 1 else "[N, L]"
        raise ValueError(f"{name} must be non-empty of shape {expected}, got {list(tensor.shape)}")


def ailp_demonstration_loss(
    demo_step_rewards: torch.Tensor, agent_step_rewards: torch.Tensor
) -> torch.Tensor:
    """Discriminator loss separating demonstration transitions from agent transitions.

    Args:
        demo_step_rewards: ``[M]`` reward-model outputs (logits) on demonstration transitions.
        agent_step_rewards: ``[K]`` outputs on agent transitions.

    Returns:
        Scalar ``mean(softplus(-f_demo)) + mean(softplus(f_agent))``: each class averaged on its
        own, as in GAIL's expectation form.
    """
    _check_steps("demo_step_rewards", demo_step_rewards, 1)
    _check_steps("agent_step_rewards", agent_step_rewards, 1)
    return F.softplus(-demo_step_rewards).mean() + F.softplus(agent_step_rewards).mean()


def ailp_preference_loss(
    step_rewards_a: torch.Tensor,
    step_rewards_b: torch.Tensor,
    prob_a: torch.Tensor,
) -> torch.Tensor:
    """Density-ratio classifier loss on the transitions of compared fragments.

    Args:
        step_rewards_a: ``[N, L]`` per-step outputs on each first fragment.
        step_rewards_b: ``[N, L]`` per-step outputs on each second fragment.
        prob_a: ``[N]`` probability that the first fragment is preferred (1, 0 or 0.5).

    Returns:
        Scalar mean over all ``2 N L`` transitions of the binary cross-entropy, where fragment
        ``a``'s steps carry label ``prob_a`` and fragment ``b``'s carry ``1 - prob_a``.
    """
    _check_steps("step_rewards_a", step_rewards_a, 2)
    _check_steps("step_rewards_b", step_rewards_b, 2)
    if step_rewards_a.shape != step_rewards_b.shape or prob_a.shape != step_rewards_a.shape[:1]:
        shapes = [list(t.shape) for t in (step_rewards_a, step_rewards_b, prob_a)]
        raise ValueError(f"expected shapes [N, L], [N, L], [N]; got {shapes}")
    labels_a = prob_a.to(step_rewards_a.dtype)[:, None].expand_as(step_rewards_a)
    loss_a = F.binary_cross_entropy_with_logits(step_rewards_a, labels_a)
    loss_b = F.binary_cross_entropy_with_logits(step_rewards_b, 1.0 - labels_a)
    return 0.5 * (loss_a + loss_b)


class AilpLoss:
    """AILP's objective as a `trainer.leopard_loss.LossFactory`.

    The demonstration loss (positive demonstrations vs the batch's agent trajectories) and the
    preference loss are summed with equal weight; a term whose data the dataset lacks is left
    out, so the same class serves the demonstrations-only setting.

    Args:
        dataset: the iteration's feedback.
        config: unused beyond the factory signature (AILP has no rationality coefficient).
    """

    def __init__(self, dataset: FeedbackDataset, config: RewardTrainingConfig) -> None:
        del config
        self.dataset = dataset
        self._strict = dataset.strict_preferences

    def __call__(self, model: RewardNet, batch: FeedbackBatch) -> torch.Tensor:
        """Demonstration loss + preference loss on one batch."""
        data = self.dataset
        terms = []
        if len(batch.positive) and len(batch.agent):
            demos = TransitionBatch.from_trajectories([data.positives[i] for i in batch.positive])
            agents = TransitionBatch.from_trajectories([data.agent[i] for i in batch.agent])
            terms.append(
                ailp_demonstration_loss(model.batch_rewards(demos), model.batch_rewards(agents))
            )
        if len(batch.preferences):
            chosen = [self._strict[k] for k in batch.preferences]
            better = [p.better.slice(data.agent[p.better.trajectory_index]) for p in chosen]
            worse = [p.worse.slice(data.agent[p.worse.trajectory_index]) for p in chosen]
            shape = (len(chosen), -1)  # fragments of one query share a length
            rewards_a = model.batch_rewards(TransitionBatch.from_trajectories(better))
            rewards_b = model.batch_rewards(TransitionBatch.from_trajectories(worse))
            terms.append(
                ailp_preference_loss(
                    rewards_a.reshape(shape),
                    rewards_b.reshape(shape),
                    rewards_a.new_ones(len(chosen)),
                )
            )
        if not terms:
            raise ValueError(
                "AILP needs positive demonstrations with agent trajectories, or "
                "preferences, and the batch holds neither"
            )
        return torch.stack(terms).sum()
