"""Reward training: recovering a known reward's ordering, normalisation, smoothness, stopping."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from trainer.config import RewardTrainingConfig
from trainer.dataset import FeedbackDataset, sample_batch
from trainer.leopard_loss import LeopardLoss, smoothness_loss
from trainer.reward_net import RewardNet, fragment_returns
from trainer.reward_training import ConvergenceRule, max_steps, train_reward_model
from trainer.types import Fragment, Preference, Ranking, Trajectory

WEIGHTS = np.array([1.0, -0.5, 0.3, 0.0])
OBS = gym.spaces.Box(-np.inf, np.inf, (4,))
ACT = gym.spaces.Box(-1.0, 1.0, (2,))


def _walk(rng: np.random.Generator, steps: int = 40, drift: float = 0.0) -> Trajectory:
    """A random walk whose known reward is ``WEIGHTS . s'`` per step."""
    moves = rng.normal(size=(steps + 1, 4)) + drift * WEIGHTS
    obs = (np.cumsum(moves, axis=0) * 0.3).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(steps, 2)).astype(np.float32)
    return Trajectory(obs, actions, obs[1:].astype(np.float64) @ WEIGHTS)


def _pairs(rng, pool, count, length=8):
    pairs = []
    for _ in range(count):
        a, b = (
            Fragment(int(rng.integers(len(pool))), int(rng.integers(0, 40 - length)), length)
            for _ in range(2)
        )
        pairs.append((a, b))
    return pairs


def _true(pool, fragment: Fragment) -> float:
    return float(fragment.slice(pool[fragment.trajectory_index]).true_return)


def _agreement(model: RewardNet, pool, pairs) -> float:
    with torch.no_grad():
        learnt_a = fragment_returns(model, [a.slice(pool[a.trajectory_index]) for a, _ in pairs])
        learnt_b = fragment_returns(model, [b.slice(pool[b.trajectory_index]) for _, b in pairs])
    truth = np.array([_true(pool, a) > _true(pool, b) for a, b in pairs])
    return float(np.mean((learnt_a > learnt_b).numpy() == truth))


def test_fitted_model_recovers_the_known_ordering_on_held_out_pairs() -> None:
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    pool = [_walk(rng) for _ in range(100)]
    answered = [
        Preference(a, b, "a" if _true(pool, a) > _true(pool, b) else "b")
        for a, b in _pairs(rng, pool, 400)
    ]
    # Positive demonstrations drift up the reward, ranked by their true return.
    positives = sorted((_walk(rng, drift=0.5) for _ in range(4)), key=lambda t: -t.true_return)
    dataset = FeedbackDataset(
        agent=tuple(pool),
        preferences=tuple(answered),
        positives=tuple(positives),
        positive_ranking=Ranking(((0,), (1,), (2,), (3,))),
    )
    model = RewardNet(OBS, ACT)
    result = train_reward_model(model, dataset, rng=rng)
    assert result.stop_reason == "converged"
    assert result.losses[-1] < result.losses[0]
    held_out = _pairs(rng, pool, 1000)
    assert _agreement(model, pool, held_out) >= 0.95


def test_dataset_weights_follow_appendix_b11_with_agents_in_excess() -> None:
    rng = np.random.default_rng(1)
    agents = tuple(_walk(rng, steps=20) for _ in range(5))
    positives = tuple(_walk(rng, steps=10) for _ in range(2))
    prefs = tuple(Preference(Fragment(0, 0, 4), Fragment(1, 0, 4), "a") for _ in range(3))
    config = RewardTrainingConfig()
    without_negatives = LeopardLoss(FeedbackDataset(agents, prefs, positives), config)
    # positives: 2 x 10 steps, each above the agents; agents: nothing below; prefs: 3 x 4.
    np.testing.assert_allclose(without_negatives.source_weights, [20 / 32, 0, 0, 12 / 32])
    negatives = (_walk(rng, steps=8),)
    with_negatives = LeopardLoss(FeedbackDataset(agents, prefs, positives, negatives), config)
    # agents now sit above a negative: tied to the 2 positives at their mean length 20 -> 40.
    np.testing.assert_allclose(with_negatives.source_weights, [20 / 72, 0, 40 / 72, 12 / 72])


def test_batch_loss_is_normalised_per_step() -> None:
    """With a constant reward each preference term is log 2, spread over 4 steps."""
    rng = np.random.default_rng(2)
    agents = tuple(_walk(rng, steps=20) for _ in range(3))
    prefs = tuple(Preference(Fragment(0, i, 4), Fragment(1, i, 4), "b") for i in range(10))
    model = RewardNet(OBS, ACT)
    for parameter in model.parameters():
        torch.nn.init.zeros_(parameter)
    config = RewardTrainingConfig(batch_preferences=5)
    loss = LeopardLoss(FeedbackDataset(agents, prefs), config)
    value = loss(model, sample_batch(loss.dataset, config, rng))
    assert float(value.detach()) == pytest.approx(math.log(2) / 4, rel=1e-6)


def test_smoothness_loss_matches_direct_loop() -> None:
    rewards = torch.tensor([1.0, 3.0, 2.0, 5.0, 5.0, 7.0], dtype=torch.float64)
    segment = torch.tensor([0, 0, 0, 1, 2, 2])
    # item 0: diffs 2, -1 -> mean 2.5; item 1: one step, left out; item 2: diff 2 -> 4.
    assert float(smoothness_loss(rewards, segment)) == pytest.approx((2.5 + 4.0) / 2)


def test_convergence_rule_needs_three_small_changes_in_a_row() -> None:
    rule = ConvergenceRule(tolerance=0.1, patience=3)
    losses = [10.0, 9.5, 9.0, 5.0, 4.9, 4.8, 4.75]
    stops = [rule.update(x) for x in losses]
    assert stops == [False, False, False, False, False, False, True]


def test_windowed_convergence_rule_watches_window_means() -> None:
    # Within a window the loss moves by 0.02 a step (the literal rule stops at step 4), but
    # the means of windows of 4 steps fall 10.0 -> 7.5 -> 5.75 -> 5.5 -> 5.4 -> 5.35: the
    # window changes are 25%, 23%, then 4.3%, 1.8%, 0.9%, so it stops after the 6th window.
    rule = ConvergenceRule(tolerance=0.1, patience=3, window=4)
    means = [10.0, 7.5, 5.75, 5.5, 5.4, 5.35]
    losses = [m + d for m in means for d in (0.03, 0.01, -0.01, -0.03)]
    stops = [rule.update(x) for x in losses]
    assert stops.index(True) == 6 * 4 - 1
    literal = ConvergenceRule(tolerance=0.1, patience=3)
    assert [literal.update(x) for x in losses].index(True) == 3


def test_convergence_window_must_be_positive() -> None:
    with pytest.raises(ValueError, match="window must be >= 1"):
        ConvergenceRule(window=0)
    with pytest.raises(ValueError, match="convergence_window"):
        RewardTrainingConfig(convergence_window=0)


def test_hard_cap_is_256_epochs_of_the_smallest_source() -> None:
    rng = np.random.default_rng(3)
    agents = tuple(_walk(rng, steps=12) for _ in range(70))
    positives = tuple(_walk(rng, steps=12, drift=1.0) for _ in range(3))
    dataset = FeedbackDataset(agent=agents, positives=positives)
    config = RewardTrainingConfig(batch_positive=2, tolerance=1e-12, max_epochs_smallest=4)
    assert max_steps(dataset, config) == 4 * 2  # 3 positives in batches of 2: 2 steps/epoch
    result = train_reward_model(RewardNet(OBS, ACT), dataset, rng=rng, config=config)
    assert result.stop_reason == "max_epochs" and result.steps == 8


def test_no_feedback_takes_no_step() -> None:
    rng = np.random.default_rng(4)
    dataset = FeedbackDataset(agent=(_walk(rng),))
    result = train_reward_model(RewardNet(OBS, ACT), dataset, rng=rng)
    assert result.stop_reason == "no_feedback" and result.steps == 0


def test_preferences_must_fit_the_pool() -> None:
    rng = np.random.default_rng(5)
    pool = (_walk(rng, steps=10),)
    with pytest.raises(ValueError, match="names agent trajectory 3, but the pool holds 1"):
        FeedbackDataset(pool, (Preference(Fragment(3, 0, 2), Fragment(0, 0, 2), "a"),))
    with pytest.raises(ValueError, match="runs past"):
        FeedbackDataset(pool, (Preference(Fragment(0, 9, 2), Fragment(0, 0, 2), "a"),))
