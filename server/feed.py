"""The feedback feed: an append-only event log whose ids are the trainer's cursor.

Events are written in the same transaction as what they announce. On SQLite writers are
serialised (``BEGIN IMMEDIATE``), so ids become visible in order. On PostgreSQL two
transactions could commit their ids out of order and a reader would skip the lower one; a
transaction-scoped advisory lock taken before writing an event serialises writers of events.
"""

from __future__ import annotations

from sqlalchemy import insert, select, text
from sqlalchemy.orm import Session

from server import convert
from server.models import (
    Answer,
    Demonstration,
    Env,
    FeedbackEvent,
    Fragment,
    Labeller,
    Query,
    Ranking,
)
from server.schemas import FeedbackItem, FeedbackPage, FragmentRef, PreferencePublic

FEED_LOCK = 0x1E0BA2D  # any constant shared by every writer of events


def add_event(*, session: Session, env_id: int, kind: str, ref_id: int) -> None:
    """Append one event to the feed, inside the caller's transaction."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": FEED_LOCK})
    session.execute(insert(FeedbackEvent).values(env_id=env_id, kind=kind, ref_id=ref_id))


def _preferences(session: Session, answer_ids: list[int]) -> dict[int, PreferencePublic]:
    fragment_a, fragment_b = Fragment.__table__.alias("fa"), Fragment.__table__.alias("fb")
    rows = session.execute(
        select(
            Answer,
            Labeller.name,
            fragment_a.c.trajectory_id,
            fragment_a.c.start,
            fragment_a.c.length,
            fragment_b.c.trajectory_id,
            fragment_b.c.start,
            fragment_b.c.length,
        )
        .join(Query, Query.id == Answer.query_id)
        .join(Labeller, Labeller.id == Answer.labeller_id)
        .join(fragment_a, fragment_a.c.id == Query.fragment_a_id)
        .join(fragment_b, fragment_b.c.id == Query.fragment_b_id)
        .where(Answer.id.in_(answer_ids))
    ).all()
    out = {}
    for answer, labeller, ta, sa, la, tb, sb, lb in rows:
        out[answer.id] = PreferencePublic(
            answer_id=answer.id,
            query_id=answer.query_id,
            fragment_a=FragmentRef(trajectory_id=ta, start=sa, length=la),
            fragment_b=FragmentRef(trajectory_id=tb, start=sb, length=lb),
            choice=answer.choice,
            labeller=labeller,
            seconds=answer.seconds,
            created_at=answer.created_at,
        )
    return out


def feedback_page(*, session: Session, env: Env, after: int, limit: int) -> FeedbackPage:
    """Events of ``env`` with cursor greater than ``after``, oldest first, at most ``limit``."""
    events = session.scalars(
        select(FeedbackEvent)
        .where(FeedbackEvent.env_id == env.id, FeedbackEvent.id > after)
        .order_by(FeedbackEvent.id)
        .limit(limit + 1)
    ).all()
    has_more = len(events) > limit
    events = events[:limit]
    ids: dict[str, list[int]] = {}
    for event in events:
        ids.setdefault(event.kind, []).append(event.ref_id)
    preferences = _preferences(session, ids.get("preference", []))
    demo_ids = ids.get("demonstration", [])
    demos = session.scalars(select(Demonstration).where(Demonstration.id.in_(demo_ids))).all()
    demonstrations = {d.id: d for d in convert.demonstrations(session, demos, env.name)}
    ranking_rows = session.scalars(
        select(Ranking).where(Ranking.id.in_(ids.get("ranking", [])))
    ).all()
    rankings = {r.id: r for r in convert.rankings(session, ranking_rows, env.name)}
    items = []
    for event in events:
        item = FeedbackItem(cursor=event.id, kind=event.kind)  # type: ignore[arg-type]
        if event.kind == "preference":
            item.preference = preferences[event.ref_id]
        elif event.kind == "demonstration":
            item.demonstration = demonstrations[event.ref_id]
        elif event.kind == "ranking":
            item.ranking = rankings[event.ref_id]
        else:
            item.demonstration_id = event.ref_id
        items.append(item)
    next_cursor = events[-1].id if events else after
    return FeedbackPage(env=env.name, items=items, next_cursor=next_cursor, has_more=has_more)
