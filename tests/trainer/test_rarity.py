"""The ``rarity`` query selection: the pool's rarest fragments, the rest by disagreement.

The pools are Discrete walks written out by hand, so which states few trajectories reach is
known without running any env.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import trainer.envs  # noqa: F401  (registers the leopard envs)
from oracle.synthetic import SyntheticFeedback
from trainer.config import ConfigError, LoopConfig, RewardNetConfig, parse_config
from trainer.envs.resolve import resolve_env
from trainer.fragments import sample_fragment_pairs
from trainer.loop import LeopardLoop
from trainer.parts import build_loop_parts
from trainer.query_selection import (
    disagreement_scores,
    preference_probabilities,
    rare_pairs,
    select_queries,
)
from trainer.rarity import fragment_rarities, rarest_fragments, state_rarity
from trainer.reward_net import RewardNet
from trainer.types import Fragment, Trajectory

STATES = gym.spaces.Discrete(10)
ACTIONS = gym.spaces.Discrete(2)


def _walk(*states: int) -> Trajectory:
    steps = len(states) - 1
    return Trajectory(np.array(states), np.zeros(steps, dtype=np.int64), np.zeros(steps))


# Every walk passes 1-3; only walk 4 reaches 4 and then 9, from its 4th transition on.
POOL = [_walk(0, 1, 2, 3, 2, 1, 2, 3, 2)] * 4 + [_walk(0, 1, 2, 3, 4, *[9] * 8)]
POOL += [_walk(0, 1, 2, 1, 2, 3, 2, 1, 0)] * 3


def test_a_state_is_as_rare_as_the_trajectories_that_reach_it_not_their_steps() -> None:
    rarity = state_rarity(POOL)
    assert rarity[9] == 1.0  # one trajectory, eight steps on it
    assert rarity[4] == 1.0
    assert rarity[1] == pytest.approx(1 / np.sqrt(8))
    assert rarity[0] == pytest.approx(1 / np.sqrt(3))  # the start is reached again only by 5-7
    assert 5 not in rarity  # never reached


def test_a_fragment_is_as_rare_as_the_rarest_state_it_reaches() -> None:
    scored = dict(fragment_rarities(POOL, 3))
    assert scored[Fragment(4, 0, 3)] == pytest.approx(1 / np.sqrt(8))  # reaches 1, 2, 3
    assert scored[Fragment(4, 1, 3)] == 1.0  # reaches 4
    assert scored[Fragment(7, 5, 3)] == pytest.approx(1 / np.sqrt(3))  # reaches 0 at the end
    assert len(scored) == 7 * 6 + 10  # every start of every trajectory


def test_the_rarest_fragments_are_asked_first_and_never_overlap() -> None:
    rarity = dict(fragment_rarities(POOL, 3))
    for seed in range(10):
        chosen = rarest_fragments(POOL, 4, fragment_length=3, rng=np.random.default_rng(seed))
        assert len(chosen) == 4
        # Walk 4's fragments starting at 1-9 reach 4 or 9; at least two fit apart.
        assert [f.trajectory_index for f in chosen[:2]] == [4, 4]
        assert [rarity[f] for f in chosen] == sorted((rarity[f] for f in chosen), reverse=True)
        for i, a in enumerate(chosen):
            for b in chosen[i + 1 :]:
                apart = a.trajectory_index != b.trajectory_index
                assert apart or a.stop <= b.start or b.stop <= a.start


def test_boxes_of_observations_cannot_be_counted() -> None:
    box = Trajectory(np.zeros((5, 2), dtype=np.float32), np.zeros((4, 1)), np.zeros(4))
    with pytest.raises(ValueError, match="Discrete observations"):
        rarest_fragments([box], 1, fragment_length=2, rng=np.random.default_rng(0))


def _config(rare_fraction: float) -> LoopConfig:
    return LoopConfig(
        queries_per_iteration=5,
        fragment_length=3,
        query_selection="rarity",
        rare_fraction=rare_fraction,
        candidate_factor=4,
        reward_model=RewardNetConfig(ensemble_size=3),
    )


def test_rarity_asks_its_share_about_rare_fragments_and_the_rest_by_disagreement() -> None:
    config = _config(0.4)  # 2 of 5 queries
    model = RewardNet(STATES, ACTIONS, config.reward_model)
    selection = select_queries(config, model, POOL, n_newest=3, rng=np.random.default_rng(5))
    assert selection.strategy == "rarity" and selection.scores is None
    assert len(selection.pairs) == 5
    rarest = rarest_fragments(POOL, 2, fragment_length=3, rng=np.random.default_rng(5))
    assert [set(pair) & set(rarest) for pair in selection.pairs[:2]] == [{f} for f in rarest]
    # The same draws again, then the candidates that disagreement scores after them.
    rng = np.random.default_rng(5)
    assert rare_pairs(config, POOL, rng=rng) == selection.pairs[:2]
    candidates = sample_fragment_pairs([t.length for t in POOL], 20, fragment_length=3, rng=rng)
    variance = disagreement_scores(preference_probabilities(model, POOL, candidates, beta=1.0))
    best = [candidates[i] for i in np.argsort(-variance, kind="stable")[:3]]
    assert selection.pairs[2:] == best
    assert selection.disagreement == pytest.approx(float(variance.mean()))


def test_rarity_puts_the_rare_fragment_on_either_side() -> None:
    config = _config(1.0)
    sides = []
    for seed in range(40):
        pairs = rare_pairs(config, POOL, rng=np.random.default_rng(seed))
        rarest = rarest_fragments(POOL, 5, fragment_length=3, rng=np.random.default_rng(seed))
        sides += [pair[0] == fragment for pair, fragment in zip(pairs, rarest, strict=True)]
        assert all(pair[0] != pair[1] for pair in pairs)
    assert 0.3 < np.mean(sides) < 0.7


def test_rarity_needs_an_ensemble() -> None:
    with pytest.raises(ConfigError, match=r"'rarity' needs reward_model\.ensemble_size >= 2"):
        parse_config(LoopConfig, {"query_selection": "rarity"}, where="test")


def _loop(env_id: str, config: LoopConfig) -> LeopardLoop:
    parts = build_loop_parts(resolve_env(env_id), config)
    feedback = SyntheticFeedback(rng=np.random.default_rng(0))
    return LeopardLoop(config, feedback, parts, rng=np.random.default_rng(0))


def test_the_loop_asks_about_the_rarest_fragments_of_its_pool() -> None:
    config = LoopConfig(
        seed=0,
        iterations=1,
        rollout_steps=1000,  # 500 random steps (two CliffWalking episodes), one agent phase
        n_envs=1,
        queries_per_iteration=4,
        fragment_length=8,
        agent={"n_steps": 64, "batch_size": 32},
        query_selection="rarity",
        rare_fraction=0.5,
        reward_model=RewardNetConfig(ensemble_size=2),
    )
    loop = _loop("leopard/CliffWalking-v0", config)
    loop.start()
    loop.iterate()
    loop.parts.close()
    selection = loop.query_selection
    assert selection is not None and selection.strategy == "rarity"
    rarity = dict(fragment_rarities(loop.pool, 8))
    highest = max(rarity.values())
    # The first two pairs each hold a fragment reaching a state fewest walks reach.
    assert [max(rarity[a], rarity[b]) for a, b in selection.pairs[:2]] == [highest, highest]
    assert len(selection.pairs) == 4 and len(loop.state.preferences) == 4


def test_a_rarity_loop_needs_discrete_observations() -> None:
    config = LoopConfig(
        rollout_steps=900,
        iterations=2,
        n_envs=1,
        query_selection="rarity",
        reward_model=RewardNetConfig(ensemble_size=2),
    )
    loop = _loop("Pendulum-v1", config)
    with pytest.raises(ValueError, match="'rarity' counts visits of Discrete observations"):
        loop.start()
    loop.parts.close()
