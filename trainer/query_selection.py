"""Which fragment pairs GetPreferences asks: the query-selection strategies.

``newest`` (the default) and ``uniform`` draw random pairs (`trainer.fragments`): biased to the
newest rollouts, or uniformly over every iteration's rollouts. ``disagreement`` and ``entropy``
draw ``candidate_factor`` times as many candidate pairs uniformly over the whole pool, score
each with the reward model, and keep the highest scores:

- disagreement: the variance over ensemble members of ``P_k(a > b) = sigmoid(beta (R_k(a) -
  R_k(b)))`` (Christiano et al., 2017): pairs the members disagree on teach the most.
- entropy: the binary entropy of the members' mean ``P(a > b)``, highest where that mean is
  nearest 1/2: pairs the model finds hardest to call.

``rarity`` asks ``rare_fraction`` of the queries about the pool's rarest fragments
(`trainer.rarity`), each against a uniformly drawn fragment, and the rest by ``disagreement``:
a candidate drawn uniformly almost never holds a state that few trajectories reach, however
the candidates are scored. Its pairs carry no scores: a rare pair's worth is not the model's
disagreement, so the daemon neither ranks nor withdraws them by it.

``beta`` is the preferences' rationality of the loss (``beta_preferences``). The score of an
asked pair is what the daemon publishes as its queue priority, and re-scoring an open query with
a newer model says whether it is still worth asking (`QuerySelection.cut`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from trainer.config import LoopConfig, QueryStrategy
from trainer.fragments import sample_fragment_pairs
from trainer.rarity import rarest_fragments
from trainer.reward_net import RewardNet, member_fragment_returns
from trainer.types import Fragment, Trajectory

Pair = tuple[Fragment, Fragment]
RANDOM: tuple[QueryStrategy, ...] = ("newest", "uniform")
SCORED: tuple[QueryStrategy, ...] = ("disagreement", "entropy")  # their pairs carry scores


def preference_probabilities(
    model: RewardNet, pool: Sequence[Trajectory], pairs: Sequence[Pair], *, beta: float
) -> np.ndarray:
    """``[K, n]``: each member's probability that the first fragment of each pair is preferred."""
    if not pairs:
        return np.zeros((model.n_members, 0))
    fragments = [f.slice(pool[f.trajectory_index]) for pair in pairs for f in pair]
    with torch.no_grad():
        returns = member_fragment_returns(model, fragments).double().cpu()
    first, second = returns[:, 0::2], returns[:, 1::2]
    return torch.sigmoid(beta * (first - second)).numpy()


def disagreement_scores(probabilities: np.ndarray) -> np.ndarray:
    """``[n]`` variance over members (axis 0) of ``[K, n]`` preference probabilities."""
    return probabilities.var(axis=0)


def entropy_scores(probabilities: np.ndarray) -> np.ndarray:
    """``[n]`` binary entropy (nats) of the members' mean preference probability."""
    mean = np.clip(probabilities.mean(axis=0), 1e-12, 1 - 1e-12)
    return -(mean * np.log(mean) + (1 - mean) * np.log(1 - mean))


_SCORES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "disagreement": disagreement_scores,
    "entropy": entropy_scores,
}


def score_pairs(
    strategy: QueryStrategy,
    model: RewardNet,
    pool: Sequence[Trajectory],
    pairs: Sequence[Pair],
    *,
    beta: float,
) -> np.ndarray:
    """``[n]`` informativeness of ``pairs`` under a scored strategy (higher: ask first)."""
    if strategy not in _SCORES:
        raise ValueError(f"query selection {strategy!r} does not score pairs; scored: {SCORED}")
    return _SCORES[strategy](preference_probabilities(model, pool, pairs, beta=beta))


@dataclass(frozen=True)
class QuerySelection:
    """One iteration's queries and how they were chosen.

    Attributes:
        strategy: the strategy that chose them.
        pairs: the pairs to ask, most informative first for a scored strategy.
        scores: ``[n]`` their scores (None for ``newest`` and ``uniform``).
        cut: the lowest score that made the selection: a pair the newest model scores below
            it would not be asked now (None for unscored strategies).
        disagreement: mean member disagreement over the pairs considered (the candidates,
            or the asked pairs of an unscored strategy); None for a single model.
    """

    strategy: QueryStrategy
    pairs: list[Pair]
    scores: np.ndarray | None = None
    cut: float | None = None
    disagreement: float | None = None


def select_queries(
    config: LoopConfig,
    model: RewardNet,
    pool: Sequence[Trajectory],
    *,
    n_newest: int,
    rng: np.random.Generator,
    cap_repeated_tails: bool = False,
) -> QuerySelection:
    """``config.queries_per_iteration`` pairs of fragments of ``pool`` by
    ``config.query_selection``.

    Args:
        config: strategy, counts, fragment length, ``newest_fraction``, ``candidate_factor``.
        model: the newest reward model (an ensemble for ``disagreement`` and ``rarity``).
        pool: every trajectory a fragment may come from, oldest first.
        n_newest: how many of the last trajectories are the newest rollouts.
        rng: draws the (candidate) pairs.
        cap_repeated_tails: draw no fragment that starts inside a trajectory's repeated tail
            after its first step (`trainer.fragments`): set for envs beyond the paper's, whose
            early ends are padded; the paper's envs keep the paper's uniform starts.
    """
    strategy, count = config.query_selection, config.queries_per_iteration
    lengths = [t.length for t in pool]
    last_starts = [t.repeated_tail_start for t in pool] if cap_repeated_tails else None
    beta = config.reward_training.beta_preferences
    if strategy in RANDOM:
        newest = strategy == "newest"
        pairs = sample_fragment_pairs(
            lengths,
            count,
            fragment_length=config.fragment_length,
            rng=rng,
            n_newest=n_newest if newest else 0,
            newest_fraction=config.newest_fraction if newest else 0.0,
            last_starts=last_starts,
        )
        disagreement = _mean_disagreement(model, pool, pairs, beta)
        return QuerySelection(strategy, pairs, disagreement=disagreement)
    rare = (
        rare_pairs(config, pool, rng=rng, last_starts=last_starts) if strategy == "rarity" else []
    )
    candidates = sample_fragment_pairs(
        lengths,
        count * config.candidate_factor,
        fragment_length=config.fragment_length,
        rng=rng,
        last_starts=last_starts,
    )
    probabilities = preference_probabilities(model, pool, candidates, beta=beta)
    scores = _SCORES["disagreement" if strategy == "rarity" else strategy](probabilities)
    # Stable, so equal scores keep the candidates' random order.
    best = np.argsort(-scores, kind="stable")[: count - len(rare)]
    pairs = rare + [candidates[i] for i in best]
    disagreement = _disagreement_of(probabilities, model)
    if strategy == "rarity":
        return QuerySelection(strategy, pairs, disagreement=disagreement)
    return QuerySelection(
        strategy,
        pairs,
        scores=scores[best],
        cut=float(scores[best].min()) if len(best) else None,
        disagreement=disagreement,
    )


def rare_pairs(
    config: LoopConfig,
    pool: Sequence[Trajectory],
    *,
    rng: np.random.Generator,
    last_starts: Sequence[int] | None = None,
) -> list[Pair]:
    """``rare_fraction`` of the queries: each of the pool's rarest fragments against a
    uniformly drawn other one."""
    length = config.fragment_length
    wanted = round(config.rare_fraction * config.queries_per_iteration)
    rarest = rarest_fragments(
        pool, wanted, fragment_length=length, rng=rng, last_starts=last_starts
    )
    partners = sample_fragment_pairs(
        [t.length for t in pool],
        len(rarest),
        fragment_length=length,
        rng=rng,
        last_starts=last_starts,
    )
    pairs = []
    for fragment, (first, second) in zip(rarest, partners, strict=True):
        other = first if first != fragment else second  # a pair's two fragments differ
        # Either side, so that a person does not learn where the rare clip is shown.
        pairs.append((fragment, other) if rng.random() < 0.5 else (other, fragment))
    return pairs


def _disagreement_of(probabilities: np.ndarray, model: RewardNet) -> float | None:
    if model.n_members < 2 or probabilities.shape[1] == 0:
        return None
    return float(disagreement_scores(probabilities).mean())


def _mean_disagreement(
    model: RewardNet, pool: Sequence[Trajectory], pairs: Sequence[Pair], beta: float
) -> float | None:
    if model.n_members < 2:
        return None
    return _disagreement_of(preference_probabilities(model, pool, pairs, beta=beta), model)
