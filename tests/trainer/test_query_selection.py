"""Query selection: each strategy picks what its definition says, on members we control.

The members are linear rewards of a 1-d observation, ``R_k(s, a, s') = w_k s'``, and every
trajectory stays at one value ``v``, so a fragment of length L returns ``L w_k v`` and member
k prefers the first fragment of a pair with probability ``sigmoid(L w_k (v_a - v_b))``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from trainer.config import ConfigError, LoopConfig, RewardNetConfig, parse_config
from trainer.fragments import sample_fragment_pairs
from trainer.query_selection import QuerySelection, score_pairs, select_queries
from trainer.reward_net import EnsembleLinear, RewardNet
from trainer.types import Fragment, Trajectory

BOX = gym.spaces.Box(-np.inf, np.inf, (1,))
LENGTH = 4
# Values of the pool's trajectories, oldest first: the two last are the newest rollouts.
VALUES = (0.0, 0.9, -0.8, 0.3, 0.25, -0.1, 0.5, 0.45, 0.05, 0.0)


def _stay(value: float, steps: int = 12) -> Trajectory:
    observations = np.full((steps + 1, 1), value, dtype=np.float32)
    return Trajectory(observations, np.zeros((steps, 1), dtype=np.float32), np.zeros(steps))


POOL = [_stay(v) for v in VALUES]


def _members(*slopes: float) -> RewardNet:
    config = RewardNetConfig(
        ensemble_size=len(slopes),
        hidden_sizes=(),
        inputs=("next_obs",),
        normalize_observations=False,
    )
    model = RewardNet(BOX, BOX, config)
    layer = model.mlp[0]
    with torch.no_grad():
        if isinstance(layer, EnsembleLinear):
            layer.weight.copy_(torch.tensor(slopes).reshape(-1, 1, 1))
        else:
            assert isinstance(layer, torch.nn.Linear)
            layer.weight.fill_(slopes[0])
        layer.bias.zero_()
    return model


def _config(strategy: str, *, members: int, queries: int = 5, factor: int = 6) -> LoopConfig:
    return LoopConfig(
        queries_per_iteration=queries,
        fragment_length=LENGTH,
        query_selection=strategy,  # type: ignore[arg-type]
        candidate_factor=factor,
        newest_fraction=1.0,
        reward_model=RewardNetConfig(ensemble_size=members),
    )


def _gap(pair: tuple[Fragment, Fragment]) -> float:
    a, b = pair
    return LENGTH * (VALUES[a.trajectory_index] - VALUES[b.trajectory_index])


def _sigmoid(x: float) -> float:
    return 1.0 / (1.0 + np.exp(-x))


def _candidates(config: LoopConfig, seed: int) -> list[tuple[Fragment, Fragment]]:
    """The candidates `select_queries` draws from ``default_rng(seed)``: uniform pairs."""
    return sample_fragment_pairs(
        [t.length for t in POOL],
        config.queries_per_iteration * config.candidate_factor,
        fragment_length=LENGTH,
        rng=np.random.default_rng(seed),
    )


def _select(config: LoopConfig, model: RewardNet, seed: int) -> QuerySelection:
    return select_queries(config, model, POOL, n_newest=2, rng=np.random.default_rng(seed))


def test_disagreement_asks_the_candidates_whose_member_probabilities_vary_most() -> None:
    # Members with slopes +1 and -1: probabilities p and 1 - p, variance ((2p - 1) / 2)^2.
    config = _config("disagreement", members=2)
    selection = _select(config, _members(1.0, -1.0), seed=7)
    candidates = _candidates(config, seed=7)
    variance = {c: ((_sigmoid(_gap(c)) - _sigmoid(-_gap(c))) / 2) ** 2 for c in candidates}
    wanted = sorted(candidates, key=lambda c: -variance[c])[:5]
    assert selection.pairs == wanted
    assert selection.scores is not None
    assert selection.scores.tolist() == pytest.approx([variance[c] for c in wanted], rel=1e-6)
    assert selection.cut == pytest.approx(min(variance[c] for c in wanted), rel=1e-6)
    mean_variance = np.mean(list(variance.values()))
    assert selection.disagreement == pytest.approx(mean_variance, rel=1e-6)


def test_entropy_asks_the_candidates_whose_mean_probability_is_nearest_one_half() -> None:
    config = _config("entropy", members=2)
    selection = _select(config, _members(0.5, 1.5), seed=8)
    candidates = _candidates(config, seed=8)

    def mean_probability(c: tuple[Fragment, Fragment]) -> float:
        return (_sigmoid(0.5 * _gap(c)) + _sigmoid(1.5 * _gap(c))) / 2

    nearest = sorted(candidates, key=lambda c: abs(mean_probability(c) - 0.5))[:5]
    assert [abs(mean_probability(c) - 0.5) for c in selection.pairs] == pytest.approx(
        [abs(mean_probability(c) - 0.5) for c in nearest]
    )
    assert selection.scores is not None and list(selection.scores) == sorted(
        selection.scores, reverse=True
    )


def test_entropy_works_with_a_single_model_and_disagreement_needs_members() -> None:
    config = _config("entropy", members=1)
    selection = _select(config, _members(1.0), seed=9)
    assert selection.disagreement is None and len(selection.pairs) == 5
    with pytest.raises(ConfigError, match="ensemble_size >= 2") as caught:
        parse_config(LoopConfig, {"query_selection": "disagreement"}, where="test")
    assert "\n" not in str(caught.value)


def test_newest_draws_from_the_newest_rollouts_and_uniform_from_every_iteration() -> None:
    model = _members(1.0, -1.0)
    newest = _select(_config("newest", members=2, queries=200), model, seed=10)
    uniform = _select(_config("uniform", members=2, queries=200), model, seed=10)
    assert newest.scores is None and uniform.scores is None

    def from_old(selection: QuerySelection) -> float:
        fragments = [f for pair in selection.pairs for f in pair]
        return float(np.mean([f.trajectory_index < len(POOL) - 2 for f in fragments]))

    assert from_old(newest) == 0.0  # newest_fraction 1: only the two last trajectories
    assert from_old(uniform) > 0.65  # 8 of 10 trajectories are older
    assert newest.disagreement is not None and newest.disagreement > 0


def test_scored_candidates_span_every_iteration() -> None:
    # The widest gap (0.9 vs -0.8) lies in the oldest rollouts; disagreement finds it.
    config = _config("disagreement", members=2, queries=1, factor=200)
    (pair,) = _select(config, _members(1.0, -1.0), seed=11).pairs
    assert {pair[0].trajectory_index, pair[1].trajectory_index} == {1, 2}


def test_rescoring_unscored_strategies_is_refused() -> None:
    with pytest.raises(ValueError, match="does not score pairs"):
        score_pairs("newest", _members(1.0), POOL, [], beta=1.0)
