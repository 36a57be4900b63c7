"""The pool's rarest fragments, by how few trajectories reach their states (not the paper's).

With preferences alone the CliffWalking agent stays stuck when no question holds the goal: the
random rollouts reach it in a few episodes, so a uniformly drawn candidate almost never does,
and no reward-model score can pick a pair that is not among the candidates
(`docs/results/cliffwalking-active/NOTES.md`). Asked with goal fragments, the same runs learn
it (`docs/results/cliffwalking-active-heldout/NOTES.md`, a ground-truth diagnostic). The goal is
far from the start, and so are its neighbours: few trajectories reach them. This module finds
such fragments without the ground truth, by count: a state's rarity is ``1 / sqrt(n)``, ``n``
the number of the pool's trajectories that reach it, and a fragment's rarity is that of the
rarest state it reaches. Counting trajectories rather than steps keeps a state that one
episode sits on for a long time (an absorbing goal) as rare as the episodes that found it.

Discrete observations only: their states can be counted as they are.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from trainer.types import Fragment, Trajectory


def _reached(trajectory: Trajectory) -> np.ndarray:
    """``[T]`` the Discrete observations a trajectory's steps reach."""
    observations = np.asarray(trajectory.observations)
    if observations.ndim != 1 or not np.issubdtype(observations.dtype, np.integer):
        raise ValueError(
            "rarity counts visits of Discrete observations; these trajectories have "
            f"observations of shape {observations.shape[1:]} and dtype {observations.dtype}"
        )
    return observations[1:]


def state_rarity(pool: Sequence[Trajectory]) -> dict[int, float]:
    """Each reached observation's rarity: ``1 / sqrt(trajectories of the pool reaching it)``."""
    reaching: dict[int, int] = {}
    for trajectory in pool:
        for state in np.unique(_reached(trajectory)).tolist():
            reaching[state] = reaching.get(state, 0) + 1
    return {state: 1.0 / np.sqrt(count) for state, count in reaching.items()}


def fragment_rarities(
    pool: Sequence[Trajectory],
    fragment_length: int,
    *,
    last_starts: Sequence[int] | None = None,
) -> list[tuple[Fragment, float]]:
    """Every fragment of ``pool`` with the rarity of the rarest state it reaches.

    Args:
        pool: the trajectories, oldest first.
        fragment_length: transitions per fragment.
        last_starts: ``[n]`` the latest start worth drawing in each trajectory
            (`trainer.fragments`); None: every start that fits.
    """
    rarity = state_rarity(pool)
    scored: list[tuple[Fragment, float]] = []
    for index, trajectory in enumerate(pool):
        if trajectory.length < fragment_length:
            continue
        step_rarity = np.array([rarity[s] for s in _reached(trajectory).tolist()])
        window = sliding_window_view(step_rarity, fragment_length).max(axis=1)
        highest = len(window) - 1
        if last_starts is not None:
            highest = min(highest, max(int(last_starts[index]), 0))
        scored += [
            (Fragment(index, start, fragment_length), float(window[start]))
            for start in range(highest + 1)
        ]
    return scored


def rarest_fragments(
    pool: Sequence[Trajectory],
    count: int,
    *,
    fragment_length: int,
    rng: np.random.Generator,
    last_starts: Sequence[int] | None = None,
) -> list[Fragment]:
    """Up to ``count`` fragments of ``pool``, rarest first, no two overlapping in one trajectory.

    Equal rarities are taken in a random order (``rng``), so a tie between many fragments
    reaching the same rare state does not always pick the earliest trajectory's.
    """
    scored = fragment_rarities(pool, fragment_length, last_starts=last_starts)
    order = rng.permutation(len(scored))
    rarities = np.array([scored[i][1] for i in order])
    chosen: list[Fragment] = []
    for position in np.argsort(-rarities, kind="stable"):
        fragment = scored[int(order[position])][0]
        if not any(_overlap(fragment, other) for other in chosen):
            chosen.append(fragment)
            if len(chosen) == count:
                break
    return chosen


def _overlap(a: Fragment, b: Fragment) -> bool:
    return a.trajectory_index == b.trajectory_index and a.start < b.stop and b.start < a.stop
