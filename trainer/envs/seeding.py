"""Per-episode seeds that keep a seeded vector env reproducible.

An env that must record the seed of every episode (to replay or re-render it later) resets each
episode with an explicit seed: a seed given to `reset` restarts the sequence, and each unseeded
reset draws the next seed from it.
"""

from __future__ import annotations

import numpy as np

SEED_BOUND = 2**31 - 1  # episode seeds fit an int64 and every RNG that takes a seed


class EpisodeSeeds:
    """The seed of each episode: the one given, else the next from the last one given."""

    def __init__(self) -> None:
        self._rng: np.random.Generator | None = None

    def next(self, seed: int | None) -> int:
        if seed is not None:
            self._rng = np.random.default_rng(int(seed))
            return int(seed)
        if self._rng is None:
            self._rng = np.random.default_rng()  # unseeded, as gymnasium's envs
        return int(self._rng.integers(SEED_BOUND))
