"""Everything the feedback feed has said so far, folded into the current state of feedback.

The server's feed is an append-only log (answers, answer changes and retractions,
demonstrations, deletions, rankings); the ledger replays it: a changed answer replaces the old one
in place, a retracted one stays in its slot marked ``"retracted"`` (so positions handed to the loop
never shift), a deleted demonstration disappears, a newer ranking of a polarity supersedes the
older one. Together with the cursor it is part of every checkpoint, so a resumed daemon
continues the feed exactly where its checkpoint left off and loses nothing.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from server.arrays import decode_npz, encode_npz
from server.schemas import FeedbackItem, FragmentRef, PreferencePublic
from trainer.types import Polarity

FetchArrays = Callable[[int], dict[str, np.ndarray]]

RETRACTED = "retracted"  # the choice of an answer its labeller took back


@dataclass(frozen=True)
class StoredPreference:
    """One answer: two fragments on server trajectories and the labeller's choice.

    Attributes:
        answer_id: the server's answer id (unique; the feed orders them).
        query_id: the query it answers.
        fragment_a, fragment_b: ``(trajectory_id, start, length)`` on the server.
        choice: ``"a"``, ``"b"``, ``"equal"``, ``"skip"`` or ``"retracted"``.
    """

    answer_id: int
    query_id: int
    fragment_a: tuple[int, int, int]
    fragment_b: tuple[int, int, int]
    choice: str

    @classmethod
    def from_public(cls, preference: PreferencePublic) -> StoredPreference:
        """From the feed's pydantic model."""

        def ref(fragment: FragmentRef) -> tuple[int, int, int]:
            return (fragment.trajectory_id, fragment.start, fragment.length)

        return cls(
            preference.answer_id,
            preference.query_id,
            ref(preference.fragment_a),
            ref(preference.fragment_b),
            preference.choice,
        )


@dataclass
class FeedbackLedger:
    """Feedback of one env as of ``cursor``.

    Attributes:
        cursor: the feed position everything up to which is folded in.
        preferences: every answer, in the feed order of its first version (skips included;
            they carry no order; retracted ones keep their slot).
        demonstrations: demonstration id -> (polarity, arrays in the npz format).
        rankings: polarity -> tiers of demonstration ids, best first (the newest ranking).
    """

    cursor: int = 0
    preferences: list[StoredPreference] = field(default_factory=list)
    demonstrations: dict[int, tuple[Polarity, dict[str, np.ndarray]]] = field(default_factory=dict)
    rankings: dict[Polarity, list[list[int]]] = field(default_factory=dict)
    _slot: dict[int, int] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._slot = {p.answer_id: i for i, p in enumerate(self.preferences)}

    def apply(self, item: FeedbackItem, fetch_demonstration: FetchArrays) -> None:
        """Fold one feed item in and move the cursor past it.

        Args:
            item: the next item of the feed (its cursor must lie beyond ours).
            fetch_demonstration: downloads a demonstration's arrays by id.
        """
        if item.cursor <= self.cursor:
            raise ValueError(f"feed went backwards: item {item.cursor} after cursor {self.cursor}")
        if item.kind == "preference" and item.preference is not None:
            self.record(StoredPreference.from_public(item.preference))
        elif item.kind == "preference_retracted" and item.answer_id is not None:
            self.retract(item.answer_id)
        elif item.kind == "demonstration" and item.demonstration is not None:
            demo = item.demonstration
            self.demonstrations[demo.id] = (demo.polarity, fetch_demonstration(demo.id))
        elif item.kind == "demonstration_deleted" and item.demonstration_id is not None:
            self.demonstrations.pop(item.demonstration_id, None)
        elif item.kind == "ranking" and item.ranking is not None:
            self.rankings[item.ranking.polarity] = [list(tier) for tier in item.ranking.tiers]
        else:
            raise ValueError(f"feed item {item.cursor} of kind {item.kind!r} carries no payload")
        self.cursor = item.cursor

    def record(self, answer: StoredPreference) -> None:
        """A new answer is appended; a changed one replaces its earlier version in place."""
        slot = self._slot.get(answer.answer_id)
        if slot is None:
            self._slot[answer.answer_id] = len(self.preferences)
            self.preferences.append(answer)
        else:
            self.preferences[slot] = answer

    def retract(self, answer_id: int) -> None:
        """Mark an answer as taken back (unknown ids: retracted before we saw them)."""
        slot = self._slot.get(answer_id)
        if slot is not None:
            self.preferences[slot] = dataclasses.replace(self.preferences[slot], choice=RETRACTED)

    def live_answers(self, start: int = 0) -> int:
        """Answers from position ``start`` on that were not taken back."""
        return sum(p.choice != RETRACTED for p in self.preferences[start:])

    def demonstration_ids(self, polarity: Polarity) -> list[int]:
        """Ids of the current demonstrations of one polarity, oldest first."""
        return sorted(i for i, (p, _arrays) in self.demonstrations.items() if p == polarity)

    def ranking(self, polarity: Polarity) -> list[list[int]]:
        """The newest ranking of a polarity, restricted to demonstrations that still exist."""
        alive = set(self.demonstration_ids(polarity))
        tiers = [[i for i in tier if i in alive] for tier in self.rankings.get(polarity, [])]
        return [tier for tier in tiers if tier]

    def counts(self) -> dict[str, int]:
        """How much feedback of each kind the ledger holds."""
        choices = [p.choice for p in self.preferences if p.choice != RETRACTED]
        return {
            "answers": len(choices),
            "preferences_strict": sum(c in ("a", "b") for c in choices),
            "preferences_equal": choices.count("equal"),
            "preferences_skipped": choices.count("skip"),
            "demonstrations_positive": len(self.demonstration_ids("positive")),
            "demonstrations_negative": len(self.demonstration_ids("negative")),
        }

    def save(self, directory: Path) -> None:
        """Write ``ledger.json`` and one npz per demonstration into ``directory``."""
        demos = directory / "demonstrations"
        demos.mkdir()
        for demo_id, (_polarity, arrays) in self.demonstrations.items():
            (demos / f"{demo_id}.npz").write_bytes(encode_npz(arrays))
        state: dict[str, Any] = {
            "cursor": self.cursor,
            "preferences": [vars(p) for p in self.preferences],
            "demonstrations": {str(i): p for i, (p, _a) in self.demonstrations.items()},
            "rankings": self.rankings,
        }
        (directory / "ledger.json").write_text(json.dumps(state))

    @classmethod
    def load(cls, directory: Path) -> FeedbackLedger:
        """Inverse of `save`."""
        state = json.loads((directory / "ledger.json").read_text())
        preferences = [
            StoredPreference(
                p["answer_id"],
                p["query_id"],
                tuple(p["fragment_a"]),
                tuple(p["fragment_b"]),
                p["choice"],
            )
            for p in state["preferences"]
        ]
        demonstrations = {
            int(i): (polarity, decode_npz((directory / "demonstrations" / f"{i}.npz").read_bytes()))
            for i, polarity in state["demonstrations"].items()
        }
        return cls(state["cursor"], preferences, demonstrations, state["rankings"])
