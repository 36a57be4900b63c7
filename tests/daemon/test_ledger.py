"""The ledger replays the feedback feed: deletions remove, newer rankings supersede, round-trips."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from server.schemas import (
    DemonstrationPublic,
    FeedbackItem,
    FragmentRef,
    PreferencePublic,
    RankingPublic,
)
from trainer.daemon.ledger import RETRACTED, FeedbackLedger, StoredPreference

NOW = datetime(2026, 1, 1, tzinfo=UTC)


def preference(cursor: int, answer_id: int, choice: str) -> FeedbackItem:
    return FeedbackItem(
        cursor=cursor,
        kind="preference",
        preference=PreferencePublic(
            answer_id=answer_id,
            query_id=answer_id + 100,
            fragment_a=FragmentRef(trajectory_id=1, start=0, length=4),
            fragment_b=FragmentRef(trajectory_id=2, start=3, length=4),
            choice=choice,  # type: ignore[arg-type]
            labeller="ann",
            seconds=1.0,
            created_at=NOW,
        ),
    )


def demonstration(cursor: int, demo_id: int, polarity: str) -> FeedbackItem:
    demo = DemonstrationPublic(
        id=demo_id,
        env="e",
        polarity=polarity,  # type: ignore[arg-type]
        uploader="ann",
        note="",
        length=2,
        sha256="0" * 64,
        created_at=NOW,
    )
    return FeedbackItem(cursor=cursor, kind="demonstration", demonstration=demo)


def ranking(cursor: int, polarity: str, tiers: list[list[int]]) -> FeedbackItem:
    public = RankingPublic(
        id=cursor,
        env="e",
        polarity=polarity,  # type: ignore[arg-type]
        tiers=tiers,
        author="ann",
        created_at=NOW,
    )
    return FeedbackItem(cursor=cursor, kind="ranking", ranking=public)


def demo_arrays(demo_id: int) -> dict[str, np.ndarray]:
    return {"observations": np.full(3, demo_id), "actions": np.arange(2)}


def replay(items: list[FeedbackItem]) -> FeedbackLedger:
    ledger = FeedbackLedger()
    for item in items:
        ledger.apply(item, demo_arrays)
    return ledger


FEED = [
    preference(1, 1, "a"),
    demonstration(2, 10, "positive"),
    demonstration(3, 11, "positive"),
    demonstration(4, 12, "negative"),
    ranking(5, "positive", [[10], [11]]),
    preference(7, 2, "skip"),
    FeedbackItem(cursor=8, kind="demonstration_deleted", demonstration_id=10),
    ranking(9, "negative", [[12]]),
    preference(10, 3, "equal"),
]


def test_replay_folds_the_feed_into_current_feedback() -> None:
    ledger = replay(FEED)
    assert ledger.cursor == 10
    assert [p.choice for p in ledger.preferences] == ["a", "skip", "equal"]
    assert ledger.preferences[0] == StoredPreference(1, 101, (1, 0, 4), (2, 3, 4), "a")
    assert ledger.demonstration_ids("positive") == [11]
    assert ledger.demonstration_ids("negative") == [12]
    assert ledger.ranking("positive") == [[11]]  # 10 was deleted after being ranked
    assert ledger.counts() == {
        "answers": 3,
        "preferences_strict": 1,
        "preferences_equal": 1,
        "preferences_skipped": 1,
        "demonstrations_positive": 1,
        "demonstrations_negative": 1,
    }


def test_a_newer_ranking_supersedes_the_older() -> None:
    ledger = replay([*FEED[:5], ranking(6, "positive", [[11, 10]])])
    assert ledger.ranking("positive") == [[11, 10]]


def test_the_feed_must_move_forward() -> None:
    ledger = replay(FEED[:2])
    with pytest.raises(ValueError, match="backwards"):
        ledger.apply(preference(2, 9, "a"), demo_arrays)


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    ledger = replay(FEED)
    ledger.save(tmp_path)
    loaded = FeedbackLedger.load(tmp_path)
    assert loaded.cursor == ledger.cursor
    assert loaded.preferences == ledger.preferences
    assert loaded.rankings == ledger.rankings
    assert loaded.demonstrations.keys() == ledger.demonstrations.keys()
    for demo_id, (polarity, arrays) in ledger.demonstrations.items():
        assert loaded.demonstrations[demo_id][0] == polarity
        np.testing.assert_array_equal(
            loaded.demonstrations[demo_id][1]["observations"], arrays["observations"]
        )


def test_a_changed_answer_replaces_the_old_one_in_its_slot() -> None:
    ledger = replay([preference(1, 1, "a"), preference(2, 2, "b"), preference(3, 1, "equal")])
    assert [(p.answer_id, p.choice) for p in ledger.preferences] == [(1, "equal"), (2, "b")]
    assert ledger.counts()["preferences_equal"] == 1 and ledger.counts()["answers"] == 2


def test_a_retracted_answer_keeps_its_slot_and_counts_for_nothing() -> None:
    items = [preference(1, 1, "a"), preference(2, 2, "b"), preference(3, 3, "a")]
    ledger = replay([*items, FeedbackItem(cursor=4, kind="preference_retracted", answer_id=2)])
    assert [(p.answer_id, p.choice) for p in ledger.preferences] == [
        (1, "a"),
        (2, RETRACTED),
        (3, "a"),
    ]
    assert ledger.live_answers() == 2 and ledger.live_answers(start=1) == 1
    assert ledger.counts()["answers"] == 2 and ledger.counts()["preferences_strict"] == 2


def test_changes_survive_a_save_and_load(tmp_path: Path) -> None:
    ledger = replay([preference(1, 1, "a"), preference(2, 2, "b")])
    ledger.save(tmp_path)
    loaded = FeedbackLedger.load(tmp_path)
    loaded.apply(preference(3, 2, "a"), demo_arrays)  # the slot index is rebuilt on load
    assert [(p.answer_id, p.choice) for p in loaded.preferences] == [(1, "a"), (2, "a")]
