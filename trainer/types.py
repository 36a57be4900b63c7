"""Plain data of the reward learning core: trajectories, fragments, feedback.

Every type is a frozen dataclass checked on construction, so a malformed trajectory or a
ranking that repeats a demonstration fails where it is made rather than deep inside training.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np

RENDER_PREFIX = "render_"

Polarity = Literal["positive", "negative"]
Choice = Literal["a", "b", "equal"]


def _check_finite(name: str, array: np.ndarray) -> None:
    if np.issubdtype(array.dtype, np.number) and not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains NaN or infinite values")


@dataclass(frozen=True)
class Trajectory:
    """One episode (or part of one) of T transitions.

    Attributes:
        observations: ``[T + 1, *obs_shape]`` (int64 ``[T + 1]`` for Discrete spaces).
        actions: ``[T, *act_shape]`` (int64 ``[T]`` for Discrete spaces).
        rewards: ``[T]`` ground-truth rewards, or None when unknown (human demonstrations).
        render: what re-renders the episode later, by name without the ``render_`` prefix:
            per-step arrays have ``T + 1`` rows, episode constants have no step axis.
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray | None = None
    render: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        observations = np.asarray(self.observations)
        actions = np.asarray(self.actions)
        if actions.ndim == 0 or actions.shape[0] < 1:
            raise ValueError(f"actions must hold at least one step, got shape {actions.shape}")
        if observations.ndim == 0 or observations.shape[0] != actions.shape[0] + 1:
            raise ValueError(
                f"observations must have T + 1 = {actions.shape[0] + 1} rows for "
                f"{actions.shape[0]} actions, got shape {observations.shape}"
            )
        _check_finite("observations", observations)
        _check_finite("actions", actions)
        object.__setattr__(self, "observations", observations)
        object.__setattr__(self, "actions", actions)
        if self.rewards is not None:
            rewards = np.asarray(self.rewards, dtype=np.float64)
            if rewards.shape != (actions.shape[0],):
                raise ValueError(
                    f"rewards must have shape [{actions.shape[0]}], got {list(rewards.shape)}"
                )
            _check_finite("rewards", rewards)
            object.__setattr__(self, "rewards", rewards)
        object.__setattr__(self, "render", {k: np.asarray(v) for k, v in self.render.items()})

    @property
    def length(self) -> int:
        """Number of transitions T."""
        return int(self.actions.shape[0])

    @cached_property
    def repeated_tail_start(self) -> int:
        """The first step of the run at the end in which the observation and the action repeat
        the last ones (``T`` when there is none), such as an episode's absorbed tail: every
        fragment that starts later in that run equals the one starting at its first step."""
        last_observation = self.observations[-1]
        steps = self.observations[:-1].reshape(self.length, -1)
        repeats = np.all(steps == last_observation.reshape(1, -1), axis=1)
        repeats &= np.all(
            self.actions.reshape(self.length, -1) == self.actions[-1].reshape(1, -1), axis=1
        )
        differs = np.flatnonzero(~repeats)
        return int(differs[-1]) + 1 if differs.size else 0

    @property
    def true_return(self) -> float:
        """Sum of the ground-truth rewards; raises if they are unknown."""
        if self.rewards is None:
            raise ValueError("this trajectory has no ground-truth rewards")
        return float(self.rewards.sum())

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The arrays of the shared npz format (``server.arrays``)."""
        arrays = {"observations": self.observations, "actions": self.actions}
        if self.rewards is not None:
            arrays["rewards"] = self.rewards
        arrays.update({RENDER_PREFIX + k: v for k, v in self.render.items()})
        return arrays

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray]) -> Trajectory:
        """Inverse of `to_arrays`; unknown keys raise ValueError naming them."""
        known = {"observations", "actions", "rewards"}
        unknown = sorted(k for k in arrays if k not in known and not k.startswith(RENDER_PREFIX))
        if unknown:
            raise ValueError(f"unknown trajectory arrays {unknown}")
        for key in ("observations", "actions"):
            if key not in arrays:
                raise ValueError(f"missing trajectory array '{key}'")
        render = {
            k[len(RENDER_PREFIX) :]: v for k, v in arrays.items() if k.startswith(RENDER_PREFIX)
        }
        return cls(arrays["observations"], arrays["actions"], arrays.get("rewards"), render)


@dataclass(frozen=True)
class Fragment:
    """Transitions ``start .. start + length - 1`` of one trajectory in a pool."""

    trajectory_index: int
    start: int
    length: int

    def __post_init__(self) -> None:
        if self.trajectory_index < 0:
            raise ValueError(f"trajectory_index must be >= 0, got {self.trajectory_index}")
        if self.start < 0:
            raise ValueError(f"fragment start must be >= 0, got {self.start}")
        if self.length < 1:
            raise ValueError(f"fragment length must be >= 1, got {self.length}")

    @property
    def stop(self) -> int:
        """One past the last transition."""
        return self.start + self.length

    def check_fits(self, trajectory: Trajectory) -> None:
        """Raise ValueError if this fragment runs past the end of ``trajectory``."""
        if self.stop > trajectory.length:
            raise ValueError(
                f"fragment {self.start}..{self.stop} runs past a trajectory of "
                f"{trajectory.length} steps"
            )

    def slice(self, trajectory: Trajectory) -> Trajectory:
        """The fragment as a trajectory of its own (render arrays are dropped)."""
        self.check_fits(trajectory)
        rewards = None if trajectory.rewards is None else trajectory.rewards[self.start : self.stop]
        return Trajectory(
            trajectory.observations[self.start : self.stop + 1],
            trajectory.actions[self.start : self.stop],
            rewards,
        )


@dataclass(frozen=True)
class Preference:
    """An answered comparison of two fragments: which one was better, or neither."""

    a: Fragment
    b: Fragment
    choice: Choice

    def __post_init__(self) -> None:
        if self.choice not in ("a", "b", "equal"):
            raise ValueError(f"choice must be 'a', 'b' or 'equal', got {self.choice!r}")

    @property
    def is_strict(self) -> bool:
        """Whether it states an order; ties carry none in RRPO, which orders strictly."""
        return self.choice != "equal"

    @property
    def better(self) -> Fragment:
        """The preferred fragment (only for strict preferences)."""
        if not self.is_strict:
            raise ValueError("an 'equal' preference has no better fragment")
        return self.a if self.choice == "a" else self.b

    @property
    def worse(self) -> Fragment:
        """The other fragment (only for strict preferences)."""
        return self.b if self.better is self.a else self.a


@dataclass(frozen=True)
class Demonstration:
    """A full trajectory given as a good (positive) or failed (negative) example."""

    trajectory: Trajectory
    polarity: Polarity

    def __post_init__(self) -> None:
        if self.polarity not in ("positive", "negative"):
            raise ValueError(f"polarity must be 'positive' or 'negative', got {self.polarity!r}")


@dataclass(frozen=True)
class Ranking:
    """Demonstrations of one polarity ranked in tiers, best tier first, ties within a tier.

    Attributes:
        tiers: indices into that polarity's list of demonstrations. Unranked demonstrations
            may be left out; no index may appear twice.
    """

    tiers: tuple[tuple[int, ...], ...]

    def __post_init__(self) -> None:
        tiers = tuple(tuple(int(i) for i in tier) for tier in self.tiers)
        flat = [i for tier in tiers for i in tier]
        if any(i < 0 for i in flat):
            raise ValueError(f"ranking indices must be >= 0, got {flat}")
        if len(set(flat)) != len(flat):
            repeated = sorted({i for i in flat if flat.count(i) > 1})
            raise ValueError(f"ranking lists demonstrations {repeated} more than once")
        if any(len(tier) == 0 for tier in tiers):
            raise ValueError("ranking tiers must not be empty")
        object.__setattr__(self, "tiers", tiers)

    def pairs(self) -> list[tuple[int, int]]:
        """Every (lower, higher) pair the tiers state, already transitively closed."""
        return [
            (low, high)
            for rank, tier in enumerate(self.tiers)
            for high in tier
            for lower_tier in self.tiers[rank + 1 :]
            for low in lower_tier
        ]

    def check_indices(self, count: int) -> None:
        """Raise ValueError if an index names none of ``count`` demonstrations."""
        bad = sorted(i for tier in self.tiers for i in tier if i >= count)
        if bad:
            raise ValueError(f"ranking names demonstrations {bad}, but only {count} exist")


@dataclass(frozen=True)
class DemonstrationSet:
    """All demonstrations of one env and their rankings, as the reward model uses them.

    Attributes:
        positives, negatives: the demonstration trajectories of each polarity.
        positive_ranking, negative_ranking: tiers over positions in ``positives`` /
            ``negatives`` (None: unranked).
    """

    positives: tuple[Trajectory, ...] = ()
    negatives: tuple[Trajectory, ...] = ()
    positive_ranking: Ranking | None = None
    negative_ranking: Ranking | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "positives", tuple(self.positives))
        object.__setattr__(self, "negatives", tuple(self.negatives))
        if self.positive_ranking is not None:
            self.positive_ranking.check_indices(len(self.positives))
        if self.negative_ranking is not None:
            self.negative_ranking.check_indices(len(self.negatives))

    @classmethod
    def from_demonstrations(
        cls,
        demonstrations: Sequence[Demonstration],
        *,
        positive_ranking: Ranking | None = None,
        negative_ranking: Ranking | None = None,
    ) -> DemonstrationSet:
        """Split demonstrations by polarity, keeping their order (rankings index into it)."""
        return cls(
            positives=tuple(d.trajectory for d in demonstrations if d.polarity == "positive"),
            negatives=tuple(d.trajectory for d in demonstrations if d.polarity == "negative"),
            positive_ranking=positive_ranking,
            negative_ranking=negative_ranking,
        )
