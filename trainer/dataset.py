"""All feedback the reward model learns from, and independent batches of each data source."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np

from trainer.config import RewardTrainingConfig
from trainer.types import Preference, Ranking, Trajectory

SOURCES = ("positive", "negative", "agent", "preferences")


@dataclass(frozen=True)
class FeedbackDataset:
    """Everything TrainRewardModel sees in one iteration.

    Attributes:
        agent: the agent trajectory pool ``D_agent``.
        preferences: answered comparisons; their fragments index into ``agent``. Ties
            ("equal") are kept for counting but carry no order.
        positives, negatives: demonstrations ``D_pos`` and ``D_neg``.
        positive_ranking, negative_ranking: ``<_pos`` and ``<_neg`` as tiers over positions in
            ``positives`` / ``negatives``.
        agent_iterations: the iteration each agent trajectory was collected in (0: the random
            rollouts), or empty when unknown (all count as 0).
    """

    agent: tuple[Trajectory, ...] = ()
    preferences: tuple[Preference, ...] = ()
    positives: tuple[Trajectory, ...] = ()
    negatives: tuple[Trajectory, ...] = ()
    positive_ranking: Ranking | None = None
    negative_ranking: Ranking | None = None
    agent_iterations: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        for name in ("agent", "preferences", "positives", "negatives", "agent_iterations"):
            object.__setattr__(self, name, tuple(getattr(self, name)))
        if self.agent_iterations and len(self.agent_iterations) != len(self.agent):
            raise ValueError(
                f"{len(self.agent_iterations)} iterations for {len(self.agent)} agent trajectories"
            )
        if self.positive_ranking is not None:
            self.positive_ranking.check_indices(len(self.positives))
        if self.negative_ranking is not None:
            self.negative_ranking.check_indices(len(self.negatives))
        for number, preference in enumerate(self.preferences):
            for fragment in (preference.a, preference.b):
                if fragment.trajectory_index >= len(self.agent):
                    raise ValueError(
                        f"preference {number} names agent trajectory "
                        f"{fragment.trajectory_index}, but the pool holds {len(self.agent)}"
                    )
                fragment.check_fits(self.agent[fragment.trajectory_index])

    @property
    def strict_preferences(self) -> tuple[Preference, ...]:
        """The preferences that state an order (ties removed)."""
        return tuple(p for p in self.preferences if p.is_strict)

    def source_sizes(self) -> dict[str, int]:
        """Number of items per data source (strict preferences only)."""
        return {
            "positive": len(self.positives),
            "negative": len(self.negatives),
            "agent": len(self.agent),
            "preferences": len(self.strict_preferences),
        }

    def recent_agent(self, until: int | None) -> np.ndarray:
        """``[A]`` bool: agent trajectories collected after iteration ``until`` (none if None)."""
        iterations = np.asarray(self.agent_iterations or [0] * len(self.agent), dtype=np.int64)
        return iterations > until if until is not None else np.zeros(len(self.agent), bool)

    def full_trajectories(self) -> tuple[Trajectory, ...]:
        """Demonstrations and agent trajectories (not preference fragments)."""
        return self.positives + self.negatives + self.agent


@dataclass(frozen=True)
class FeedbackBatch:
    """Indices drawn from each source of a `FeedbackDataset` for one gradient step.

    Attributes:
        positive, negative, agent: ``[b_s]`` int64 positions in that source.
        preferences: ``[b_p]`` int64 positions in the dataset's ``strict_preferences``.
        member_weights: for an ensemble, each member's bootstrap multiplicity of every drawn
            item, ``{source: [K, b_s]}`` (`Bootstrap.weigh`); None: every item counts once
            for every member.
    """

    positive: np.ndarray
    negative: np.ndarray
    agent: np.ndarray
    preferences: np.ndarray
    member_weights: Mapping[str, np.ndarray] | None = None


def batch_sizes(config: RewardTrainingConfig) -> dict[str, int]:
    """The configured batch size of each source."""
    return {
        "positive": config.batch_positive,
        "negative": config.batch_negative,
        "agent": config.batch_agent,
        "preferences": config.batch_preferences,
    }


def sample_batch(
    dataset: FeedbackDataset, config: RewardTrainingConfig, rng: np.random.Generator
) -> FeedbackBatch:
    """Draw each source's batch independently, without replacement within a batch."""
    sizes = dataset.source_sizes()
    wanted = batch_sizes(config)
    drawn = {
        name: np.sort(rng.choice(sizes[name], size=min(wanted[name], sizes[name]), replace=False))
        for name in SOURCES
    }
    positive, negative, agent, preferences = (drawn[name].astype(np.int64) for name in SOURCES)
    return FeedbackBatch(positive, negative, agent, preferences)


@dataclass(frozen=True)
class Bootstrap:
    """Each ensemble member's bootstrap of a dataset, as multiplicities.

    Member k's bootstrap resamples each source with replacement to its own size (positives,
    negatives, agent trajectories: their terms of the demonstration order; strict
    preferences: their one-pair orders). A batch is drawn once for all members; member k
    weighs each drawn item's term (and its normalising factor) by its multiplicity, so an
    item absent from k's bootstrap teaches k nothing.

    Attributes:
        counts: ``{source: [K, size]}`` float multiplicities.
    """

    counts: Mapping[str, np.ndarray]

    @classmethod
    def draw(cls, dataset: FeedbackDataset, members: int, rng: np.random.Generator) -> Bootstrap:
        """Multinomial resampling counts of every source, for ``members`` members."""
        counts = {}
        for name, size in dataset.source_sizes().items():
            if size == 0:
                counts[name] = np.zeros((members, 0))
                continue
            uniform = np.full(size, 1.0 / size)
            counts[name] = rng.multinomial(size, uniform, size=members).astype(np.float64)
        return cls(counts)

    @property
    def members(self) -> int:
        return len(next(iter(self.counts.values())))

    def weigh(self, batch: FeedbackBatch) -> FeedbackBatch:
        """``batch`` with each member's multiplicities of its items."""
        weights = {name: self.counts[name][:, getattr(batch, name)] for name in SOURCES}
        return replace(batch, member_weights=weights)


def restrict_ranking(ranking: Ranking | None, chosen: np.ndarray) -> Ranking | None:
    """The ranking among the ``chosen`` positions only, renumbered ``0..len(chosen)-1``."""
    if ranking is None:
        return None
    position = {int(index): p for p, index in enumerate(chosen)}
    tiers = tuple(tuple(position[i] for i in tier if i in position) for tier in ranking.tiers)
    tiers = tuple(tier for tier in tiers if tier)
    return Ranking(tiers) if tiers else None
