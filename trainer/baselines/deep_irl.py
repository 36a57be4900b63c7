"""MaxEnt deep IRL (Wulfmeier et al. 2015) in its deterministic-dynamics form.

With deterministic dynamics, MaxEnt IRL models ``P(tau) = exp(beta R(tau)) / Z``. The
demonstrations' negative log-likelihood is ``-mean_d beta R(tau_d) + log Z``, and ``Z`` (a sum
over all trajectories) is estimated from the agent's own trajectories,
``log Z ≈ logsumexp_i beta R(tau_i) - log N`` (the sample-based estimate of Finn et al. 2016 with
uniform importance weights). Its gradient is the familiar "demonstration feature expectations
minus the softmax-weighted agent expectations".

The loss is unbounded below (push agent returns to -inf), which is why DeepIRL trains a fixed
number of epochs per iteration rather than to convergence.
"""

from __future__ import annotations

import math

import torch

from trainer.config import RewardTrainingConfig
from trainer.dataset import FeedbackBatch, FeedbackDataset
from trainer.reward_net import RewardNet, fragment_returns


def maxent_irl_loss(
    demo_returns: torch.Tensor,
    agent_returns: torch.Tensor,
    *,
    beta: float = 1.0,
) -> torch.Tensor:
    """Negative log-likelihood of demonstrations with the partition function over agent samples.

    Args:
        demo_returns: ``[D]`` predicted return of each (positive) demonstration.
        agent_returns: ``[N]`` predicted return of each agent trajectory (same length as the
            demonstrations, so returns are comparable).
        beta: rationality coefficient.

    Returns:
        Scalar loss ``-mean(beta * demo_returns) + logsumexp(beta * agent_returns) - log N``.
    """
    for name, tensor in (("demo_returns", demo_returns), ("agent_returns", agent_returns)):
        if tensor.ndim != 1 or tensor.numel() == 0:
            raise ValueError(f"{name} must be a non-empty vector [n], got {list(tensor.shape)}")
    if beta <= 0:
        raise ValueError(f"beta must be positive, got {beta}")
    log_partition = torch.logsumexp(beta * agent_returns, dim=0) - math.log(agent_returns.numel())
    return -(beta * demo_returns).mean() + log_partition


class MaxEntIrlLoss:
    """DeepIRL's objective as a `trainer.leopard_loss.LossFactory`: positive demonstrations
    against the agent trajectories of the batch (the partition-function samples).

    Args:
        dataset: the iteration's feedback; its positives and agent pool are used.
        config: ``beta_demonstrations`` is the MaxEnt rationality.
    """

    def __init__(self, dataset: FeedbackDataset, config: RewardTrainingConfig) -> None:
        self.dataset = dataset
        self.beta = config.beta_demonstrations

    def __call__(self, model: RewardNet, batch: FeedbackBatch) -> torch.Tensor:
        """MaxEnt NLL of the batch's positive demonstrations."""
        if len(batch.positive) == 0 or len(batch.agent) == 0:
            raise ValueError("DeepIRL needs positive demonstrations and agent trajectories")
        demos = [self.dataset.positives[i] for i in batch.positive]
        agents = [self.dataset.agent[i] for i in batch.agent]
        returns = fragment_returns(model, demos + agents)
        return maxent_irl_loss(returns[: len(demos)], returns[len(demos) :], beta=self.beta)
