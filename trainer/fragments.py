"""GetPreferences' sampling: random pairs of fixed-length fragments, biased to new trajectories."""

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
    eligible = np.flatnonzero(sizes >= fragment_length)
    if eligible.size == 0 or (eligible.size == 1 and sizes[eligible[0]] == fragment_length):
        raise ValueError(
            f"no two distinct fragments of length {fragment_length} in trajectories of "
            f"lengths {sorted(set(sizes.tolist()))}"
        )
    newest = eligible[eligible >= len(sizes) - n_newest]
    if newest.size == 1 and sizes[newest[0]] == fragment_length:
        newest = newest[:0]  # one fragment alone cannot make a pair

    def draw() -> Fragment:
        pool = newest if newest.size and rng.random() < newest_fraction else eligible
        index = int(rng.choice(pool))
        start = int(rng.integers(0, sizes[index] - fragment_length + 1))
        return Fragment(index, start, fragment_length)

    pairs: list[tuple[Fragment, Fragment]] = []
    while len(pairs) < n_pairs:
        a, b = draw(), draw()
        if a != b:
            pairs.append((a, b))
    return pairs
