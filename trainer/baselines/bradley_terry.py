"""RLHF's Bradley–Terry preference loss (Christiano et al. 2017; paper eq. 1)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from trainer.config import RewardTrainingConfig
from trainer.dataset import FeedbackBatch, FeedbackDataset
from trainer.reward_net import RewardNet, fragment_returns


def bradley_terry_loss(
    returns_a: torch.Tensor,
    returns_b: torch.Tensor,
    prob_a: torch.Tensor,
    *,
    beta: float = 1.0,
) -> torch.Tensor:
    """Mean negative log-likelihood of preferences under the Bradley–Terry model.

    ``P(a ≻ b) = sigmoid(beta * (R(a) - R(b)))``; a preference for ``a`` is the label 1, for
    ``b`` the label 0, and "equal" the label 0.5 (Christiano et al.'s treatment of ties).

    Args:
        returns_a: ``[N]`` predicted return (sum of per-step rewards) of each first fragment.
        returns_b: ``[N]`` predicted return of each second fragment.
        prob_a: ``[N]`` the label: probability that the first fragment is preferred.
        beta: rationality coefficient.

    Returns:
        Scalar loss, the mean over the N pairs.
    """
    if returns_a.shape != returns_b.shape or returns_a.shape != prob_a.shape:
        shapes = [list(t.shape) for t in (returns_a, returns_b, prob_a)]
        raise ValueError(f"returns_a, returns_b and prob_a must share one shape [N], got {shapes}")
    if returns_a.ndim != 1 or returns_a.numel() == 0:
        raise ValueError(f"expected a non-empty batch of shape [N], got {list(returns_a.shape)}")
    if beta <= 0:
        raise ValueError(f"beta must be positive, got {beta}")
    logits = beta * (returns_a - returns_b)
    # BCE with logits is softplus(-logit) for label 1 and softplus(logit) for label 0, computed
    # stably for large return gaps.
    return F.binary_cross_entropy_with_logits(logits, prob_a.to(logits.dtype))


class BradleyTerryLoss:
    """RLHF's objective as a `trainer.leopard_loss.LossFactory`: preferences only.

    Args:
        dataset: the iteration's feedback; only its strict preferences are used.
        config: ``beta_preferences`` is the Bradley–Terry rationality.
    """

    def __init__(self, dataset: FeedbackDataset, config: RewardTrainingConfig) -> None:
        self.dataset = dataset
        self.beta = config.beta_preferences
        self._strict = dataset.strict_preferences

    def __call__(self, model: RewardNet, batch: FeedbackBatch) -> torch.Tensor:
        """Mean Bradley–Terry NLL of the batch's preferences."""
        if len(batch.preferences) == 0:
            raise ValueError("Bradley–Terry needs preferences, and the batch holds none")
        agent = self.dataset.agent
        chosen = [self._strict[k] for k in batch.preferences]
        fragments = [p.better.slice(agent[p.better.trajectory_index]) for p in chosen]
        fragments += [p.worse.slice(agent[p.worse.trajectory_index]) for p in chosen]
        returns = fragment_returns(model, fragments)
        n = len(chosen)
        return bradley_terry_loss(returns[:n], returns[n:], returns.new_ones(n), beta=self.beta)
