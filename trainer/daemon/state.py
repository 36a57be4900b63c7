"""What a checkpoint holds besides the two models, and its files on disk.

A checkpoint is written at the end of every iteration of the loop (and after the initial
random rollouts), *before* that iteration's new rollouts are uploaded. A daemon killed at any
later moment resumes from it and repeats at most one iteration; repeating is harmless because
the same rollouts are uploaded again with the same idempotency keys, and the query pairs are
drawn from the saved Generator state, so they too are the same pairs under the same keys; the
server answers both with what it already stored.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from server.arrays import decode_npz, encode_npz
from trainer.daemon.ledger import FeedbackLedger
from trainer.types import Trajectory


@dataclass
class DaemonState:
    """The resumable state of a run between two iterations.

    Attributes:
        iteration: iterations completed (0: only the random rollouts are done).
        rng_state: the loop Generator's ``bit_generator.state``.
        pool: the loop's agent trajectory pool ``D_agent`` (all uploaded).
        pool_ids: server id of each pool trajectory.
        new_trajectories: the latest rollouts (``D_new-trajectories``), maybe not uploaded.
        ledger: all feedback pulled so far, with the feed cursor.
        delivered: how many of the ledger's answers the loop has already been given.
        metrics: the history published to the runs API.
    """

    iteration: int = 0
    rng_state: dict[str, Any] = field(default_factory=dict)
    pool: list[Trajectory] = field(default_factory=list)
    pool_ids: list[int] = field(default_factory=list)
    new_trajectories: list[Trajectory] = field(default_factory=list)
    ledger: FeedbackLedger = field(default_factory=FeedbackLedger)
    delivered: int = 0
    metrics: list[dict[str, Any]] = field(default_factory=list)

    def __post_init__(self) -> None:
        if len(self.pool_ids) != len(self.pool):
            raise ValueError(f"{len(self.pool_ids)} server ids for {len(self.pool)} trajectories")
        if not 0 <= self.delivered <= len(self.ledger.preferences):
            raise ValueError(f"delivered={self.delivered} is outside the ledger's answers")

    @property
    def label(self) -> str:
        """Checkpoint label, e.g. ``it0003``."""
        return f"it{self.iteration:04d}"

    def save(self, directory: Path, *, previous: Path | None = None) -> None:
        """Write ``state.json``, the trajectories and the ledger into ``directory``.

        Args:
            directory: an empty directory.
            previous: the last checkpoint's directory; pool files it shares with this state
                are hard-linked instead of written again (the pool only grows at its end, so
                checkpoints would otherwise cost quadratic disk traffic over a run).
        """
        _save_trajectories(directory / "pool", self.pool, reuse=self._shared_pool(previous))
        _save_trajectories(directory / "new", self.new_trajectories)
        ledger = directory / "ledger"
        ledger.mkdir()
        self.ledger.save(ledger)
        scalars = {
            "iteration": self.iteration,
            "rng_state": self.rng_state,
            "pool_ids": self.pool_ids,
            "delivered": self.delivered,
            "metrics": self.metrics,
        }
        (directory / "state.json").write_text(json.dumps(scalars, default=_json_int))

    def _shared_pool(self, previous: Path | None) -> list[Path]:
        """Pool files of ``previous`` that hold this pool's first trajectories."""
        if previous is None:
            return []
        earlier = json.loads((previous / "state.json").read_text())["pool_ids"]
        # Server ids name uploaded trajectories uniquely: equal ids, equal content.
        if earlier != self.pool_ids[: len(earlier)]:
            return []
        return sorted((previous / "pool").glob("*.npz"))[: len(earlier)]

    @classmethod
    def load(cls, directory: Path) -> DaemonState:
        """Inverse of `save`."""
        scalars = json.loads((directory / "state.json").read_text())
        return cls(
            iteration=scalars["iteration"],
            rng_state=scalars["rng_state"],
            pool=_load_trajectories(directory / "pool"),
            pool_ids=scalars["pool_ids"],
            new_trajectories=_load_trajectories(directory / "new"),
            ledger=FeedbackLedger.load(directory / "ledger"),
            delivered=scalars["delivered"],
            metrics=scalars["metrics"],
        )


def _json_int(value: Any) -> Any:
    # Some bit generators keep numpy integers in their state.
    if isinstance(value, np.integer):
        return int(value)
    raise TypeError(f"cannot serialise {type(value).__name__} into a checkpoint")


def _save_trajectories(
    directory: Path, trajectories: list[Trajectory], *, reuse: list[Path] | None = None
) -> None:
    directory.mkdir()
    reuse = reuse or []
    for index, trajectory in enumerate(trajectories):
        path = directory / f"{index:06d}.npz"
        if index < len(reuse):
            os.link(reuse[index], path)
        else:
            path.write_bytes(encode_npz(trajectory.to_arrays()))


def _load_trajectories(directory: Path) -> list[Trajectory]:
    files = sorted(directory.glob("*.npz"))
    return [Trajectory.from_arrays(decode_npz(path.read_bytes())) for path in files]
