"""GetPreferences' sampling: random pairs of fixed-length fragments, biased to new trajectories.

A trajectory that ends in a run of repeated steps (an early end padded to the horizon in the
absorbing state, `trainer.rollout`) may cap its starts at that run's first step
(``last_starts``): every later fragment is the same fragment again. Without the cap, a CartPole
episode whose pole falls at step 20 of 500 gives 32-step fragments that lie wholly in the
absorbing state 95% of the time, and a pair of two of them teaches nothing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from trainer.types import Fragment


def sample_fragment_pairs(
    lengths: Sequence[int],
    n_pairs: int,
    *,
    fragment_length: int,
    rng: np.random.Generator,
    n_newest: int = 0,
    newest_fraction: float = 0.5,
    last_starts: Sequence[int] | None = None,
) -> list[tuple[Fragment, Fragment]]:
    """Draw ``n_pairs`` pairs of fragments from a trajectory pool.

    Each fragment independently comes from one of the ``n_newest`` last trajectories with
    probability ``newest_fraction`` and from the whole pool otherwise; its trajectory is drawn
    uniformly among those long enough, its start uniformly among the valid ones. A pair never
    repeats the same fragment.

    Args:
        lengths: ``[n]`` transitions of each trajectory in the pool, oldest first.
        n_pairs: how many pairs to draw.
        fragment_length: transitions per fragment.
        rng: the source of randomness.
        n_newest: how many of the last trajectories count as new.
        newest_fraction: the bias towards them, in ``[0, 1]``.
        last_starts: ``[n]`` the latest start worth drawing in each trajectory (e.g.
            `Trajectory.repeated_tail_start`); None: every start that fits.

    Raises:
        ValueError: if no trajectory holds a fragment of that length, or the arguments are
            out of range.
    """
    if fragment_length < 1 or n_pairs < 0:
        raise ValueError("fragment_length must be >= 1 and n_pairs >= 0")
    if not 0.0 <= newest_fraction <= 1.0:
        raise ValueError(f"newest_fraction must lie in [0, 1], got {newest_fraction}")
    if not 0 <= n_newest <= len(lengths):
        raise ValueError(f"n_newest must lie in [0, {len(lengths)}], got {n_newest}")
    sizes = np.asarray(lengths, dtype=np.int64)
    highest = sizes - fragment_length
    if last_starts is not None:
        if len(last_starts) != len(sizes):
            raise ValueError(f"last_starts has {len(last_starts)} entries for {len(sizes)} lengths")
        highest = np.minimum(highest, np.maximum(np.asarray(last_starts, dtype=np.int64), 0))
    eligible = np.flatnonzero(sizes >= fragment_length)
    if int((highest[eligible] + 1).sum()) < 2:
        raise ValueError(
            f"no two distinct fragments of length {fragment_length} in trajectories of "
            f"lengths {sorted(set(sizes.tolist()))}"
        )
    newest = eligible[eligible >= len(sizes) - n_newest]
    if int((highest[newest] + 1).sum()) < 2:
        newest = newest[:0]  # one fragment alone cannot make a pair

    def draw() -> Fragment:
        pool = newest if newest.size and rng.random() < newest_fraction else eligible
        index = int(rng.choice(pool))
        start = int(rng.integers(0, highest[index] + 1))
        return Fragment(index, start, fragment_length)

    pairs: list[tuple[Fragment, Fragment]] = []
    while len(pairs) < n_pairs:
        a, b = draw(), draw()
        if a != b:
            pairs.append((a, b))
    return pairs
