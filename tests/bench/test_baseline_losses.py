"""The baseline losses against direct definitions written out by hand."""

from __future__ import annotations

import math

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from trainer.baselines.ailp import ailp_demonstration_loss, ailp_preference_loss
from trainer.baselines.bradley_terry import bradley_terry_loss
from trainer.baselines.deep_irl import maxent_irl_loss

finite = st.floats(-30.0, 30.0, allow_nan=False)


def _t(values: list) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=8), st.floats(0.1, 3.0))
def test_bradley_terry_is_mean_softplus_of_return_gap(pairs: list, beta: float) -> None:
    returns_a = _t([a for a, _ in pairs])
    returns_b = _t([b for _, b in pairs])
    expected = sum(math.log1p(math.exp(-beta * (a - b))) for a, b in pairs) / len(pairs)
    loss = bradley_terry_loss(
        returns_a, returns_b, torch.ones(len(pairs), dtype=torch.float64), beta=beta
    )
    assert loss.item() == pytest.approx(expected, rel=1e-9, abs=1e-12)


def test_bradley_terry_label_zero_prefers_b_and_half_is_a_tie() -> None:
    returns_a, returns_b = _t([2.0]), _t([-1.0])
    # b preferred: -log(1 - sigmoid(3)) = log(1 + e^3).
    b_loss = bradley_terry_loss(returns_a, returns_b, _t([0.0]))
    assert b_loss.item() == pytest.approx(math.log1p(math.exp(3.0)))
    # A tie is the average of both directions' negative log-likelihoods.
    tie = bradley_terry_loss(returns_a, returns_b, _t([0.5]))
    assert tie.item() == pytest.approx(
        0.5 * (math.log1p(math.exp(-3.0)) + math.log1p(math.exp(3.0)))
    )


def test_bradley_terry_gradient_raises_the_preferred_return() -> None:
    returns_a = torch.zeros(1, requires_grad=True)
    returns_b = torch.zeros(1, requires_grad=True)
    bradley_terry_loss(returns_a, returns_b, torch.ones(1)).backward()
    assert returns_a.grad is not None and returns_b.grad is not None
    assert returns_a.grad.item() == pytest.approx(-0.5)
    assert returns_b.grad.item() == pytest.approx(0.5)


def test_bradley_terry_rejects_mismatched_shapes() -> None:
    with pytest.raises(ValueError, match="share one shape"):
        bradley_terry_loss(torch.zeros(2), torch.zeros(3), torch.ones(2))
    with pytest.raises(ValueError, match="beta must be positive"):
        bradley_terry_loss(torch.zeros(2), torch.zeros(2), torch.ones(2), beta=0.0)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(finite, min_size=1, max_size=5),
    st.lists(finite, min_size=1, max_size=9),
    st.floats(0.1, 2.0),
)
def test_maxent_irl_is_demo_nll_with_sampled_partition(
    demos: list, agents: list, beta: float
) -> None:
    log_z = math.log(sum(math.exp(beta * r) for r in agents) / len(agents))
    expected = -sum(beta * d for d in demos) / len(demos) + log_z
    loss = maxent_irl_loss(_t(demos), _t(agents), beta=beta)
    assert loss.item() == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_maxent_irl_gradient_is_demo_minus_softmax_weighted_agent() -> None:
    demos = torch.tensor([1.0, 3.0], requires_grad=True)
    agents = torch.tensor([0.0, math.log(3.0)], requires_grad=True)
    maxent_irl_loss(demos, agents).backward()
    assert demos.grad is not None and agents.grad is not None
    assert demos.grad.tolist() == pytest.approx([-0.5, -0.5])
    # softmax of [0, log 3] is [1/4, 3/4]
    assert agents.grad.tolist() == pytest.approx([0.25, 0.75])


def test_maxent_irl_is_unbounded_below() -> None:
    # Why DeepIRL needs a fixed epoch budget: pushing agent returns down lowers the loss forever.
    demos = _t([0.0])
    losses = [maxent_irl_loss(demos, _t([-gap, -gap])).item() for gap in (1.0, 10.0, 100.0)]
    assert losses == pytest.approx([-1.0, -10.0, -100.0])


def test_maxent_irl_rejects_empty_inputs() -> None:
    with pytest.raises(ValueError, match="agent_returns must be a non-empty vector"):
        maxent_irl_loss(torch.zeros(2), torch.zeros(0))


def test_ailp_demonstration_loss_is_two_class_logistic() -> None:
    demo, agent = _t([0.0, 2.0]), _t([-1.0, 1.0, 0.0])
    softplus = lambda x: math.log1p(math.exp(x))  # noqa: E731
    expected = (softplus(-0.0) + softplus(-2.0)) / 2 + (
        softplus(-1.0) + softplus(1.0) + softplus(0.0)
    ) / 3
    assert ailp_demonstration_loss(demo, agent).item() == pytest.approx(expected)


def test_ailp_preference_loss_labels_each_fragments_steps() -> None:
    a = _t([[1.0, -1.0], [0.5, 0.0]])
    b = _t([[0.0, 2.0], [-0.5, 1.5]])
    prob_a = _t([1.0, 0.0])
    softplus = lambda x: math.log1p(math.exp(x))  # noqa: E731
    # pair 0: a preferred -> a steps label 1, b steps label 0; pair 1 the other way round.
    terms = [
        softplus(-1.0),
        softplus(1.0),
        softplus(0.0),
        softplus(2.0),
        softplus(0.5),
        softplus(0.0),
        softplus(0.5),
        softplus(-1.5),
    ]
    assert ailp_preference_loss(a, b, prob_a).item() == pytest.approx(sum(terms) / len(terms))


def test_ailp_preference_loss_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"\[N, L\]"):
        ailp_preference_loss(torch.zeros(2, 3), torch.zeros(2, 4), torch.ones(2))
    with pytest.raises(ValueError, match="step_rewards_a must be non-empty"):
        ailp_preference_loss(torch.zeros(3), torch.zeros(3), torch.ones(3))
