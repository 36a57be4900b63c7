"""Leasing and answering queries: the labelling hot path, as a few prepared SQL statements.

Every lease or answer is one short write transaction of two to four indexed statements, run
on `server.hotpath`'s dedicated connection (see there why). The SQL is portable between
SQLite and PostgreSQL (``ON CONFLICT``, ``RETURNING``, ``TRUE``); PostgreSQL also gets
``FOR UPDATE SKIP LOCKED`` so concurrent leasers skip a query another is leasing.

Time is passed in as Unix seconds so callers (and tests) decide what "now" is.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from server.errors import Conflict, NotFound
from server.feed import FEED_LOCK
from server.hotpath import SQL, Cursor
from server.models import utcnow
from server.schemas import AnswerPublic, Choice, FragmentRef, QueryLease

_SELECT = """
SELECT q.id, e.name, q.priority, fa.trajectory_id, fa.start, fa.length,
       fb.trajectory_id, fb.start, fb.length
FROM {source}
JOIN envs e ON e.id = q.env_id
JOIN fragments fa ON fa.id = q.fragment_a_id
JOIN fragments fb ON fb.id = q.fragment_b_id
WHERE q.is_open = TRUE {env_filter} {condition}
ORDER BY q.priority DESC, q.id
LIMIT 1 {lock}
"""
# The lease this labeller already holds, if any: leasing again renews it.
_HELD_SOURCE = "leases l JOIN queries q ON q.id = l.query_id"
_HELD_CONDITION = "AND l.labeller_id = :me AND l.expires_at > :now"
# The best query with room for this labeller: not answered by it, and fewer answers plus
# other labellers' live leases than it wants.
_CANDIDATE_CONDITION = """
  AND NOT EXISTS (SELECT 1 FROM answers a WHERE a.query_id = q.id AND a.labeller_id = :me)
  AND q.answers_count + (
        SELECT count(*) FROM leases l
        WHERE l.query_id = q.id AND l.expires_at > :now AND l.labeller_id <> :me
      ) < q.answers_wanted"""


def _select(source: str, condition: str, *, by_env: bool, lock: str = "") -> SQL:
    env_filter = "AND q.env_id = :env_id" if by_env else ""
    return SQL(_SELECT.format(source=source, condition=condition, env_filter=env_filter, lock=lock))


_LEASE_SQL = {
    (dialect, by_env): (
        _select(_HELD_SOURCE, _HELD_CONDITION, by_env=by_env),
        _select(
            "queries q",
            _CANDIDATE_CONDITION,
            by_env=by_env,
            lock="FOR UPDATE OF q SKIP LOCKED" if dialect == "postgresql" else "",
        ),
    )
    for dialect in ("sqlite", "postgresql")
    for by_env in (False, True)
}
_ENV_ID = SQL("SELECT id FROM envs WHERE name = :name")
_UPSERT_LEASE = SQL(
    "INSERT INTO leases (query_id, labeller_id, expires_at) VALUES (:query_id, :me, :expires_at) "
    "ON CONFLICT (query_id, labeller_id) DO UPDATE SET expires_at = excluded.expires_at"
)
_RELEASE = SQL(
    "DELETE FROM leases WHERE query_id = :query_id AND labeller_id = :me AND expires_at > :now"
)
_COUNT_ANSWER = SQL(
    "UPDATE queries SET answers_count = answers_count + 1, "
    "is_open = (answers_count + 1 < answers_wanted) "
    "WHERE id = :query_id AND answers_count < answers_wanted RETURNING env_id"
)
_INSERT_ANSWER = SQL(
    "INSERT INTO answers (query_id, labeller_id, choice, seconds, created_at) "
    "VALUES (:query_id, :me, :choice, :seconds, :created_at) RETURNING id"
)
_INSERT_EVENT = SQL(
    "INSERT INTO feedback_events (env_id, kind, ref_id) VALUES (:env_id, 'preference', :ref_id)"
)
_ADVISORY_LOCK = SQL("SELECT pg_advisory_xact_lock(:key)")

_QUERY_EXISTS = SQL("SELECT 1 FROM queries WHERE id = :query_id")
_MY_ANSWER = SQL("SELECT id FROM answers WHERE query_id = :query_id AND labeller_id = :me")
_MY_LEASE = SQL("SELECT expires_at FROM leases WHERE query_id = :query_id AND labeller_id = :me")


def lease_query(
    *,
    cursor: Cursor,
    labeller_id: int,
    env_name: str | None,
    seconds: float,
    now: float,
) -> QueryLease | None:
    """Lease the best query for this labeller, or renew the one it already holds.

    The best query is open, not answered by this labeller, has room for another answer once
    others' live leases are counted, and has the highest priority (oldest first among equals).

    Raises:
        NotFound: unknown env.
    """
    env_id = None
    if env_name is not None:
        env = cursor.one(_ENV_ID, {"name": env_name})
        if env is None:
            raise NotFound(f"unknown env {env_name!r}; register it first with POST /api/v1/envs")
        env_id = env[0]
    return _lease(cursor, labeller_id, env_id, seconds, now)


def _lease(
    cursor: Cursor, labeller_id: int, env_id: int | None, seconds: float, now: float
) -> QueryLease | None:
    params: dict[str, Any] = {"me": labeller_id, "now": now, "env_id": env_id}
    held, candidate = _LEASE_SQL[(cursor.dialect, env_id is not None)]
    row = cursor.one(held, params) or cursor.one(candidate, params)
    if row is None:
        return None
    expires_at = now + seconds
    cursor.run(_UPSERT_LEASE, params | {"query_id": row[0], "expires_at": expires_at})
    return QueryLease(
        query_id=row[0],
        env=row[1],
        fragment_a=FragmentRef(trajectory_id=row[3], start=row[4], length=row[5]),
        fragment_b=FragmentRef(trajectory_id=row[6], start=row[7], length=row[8]),
        priority=row[2],
        expires_at=datetime.fromtimestamp(expires_at, UTC),
    )


def answer_query(
    *,
    cursor: Cursor,
    labeller_id: int,
    labeller_name: str,
    query_id: int,
    choice: Choice,
    seconds: float,
    now: float,
    lease_next_seconds: float | None = None,
) -> AnswerPublic:
    """Record an answer to a query this labeller holds a live lease on, and announce it.

    With ``lease_next_seconds``, the same transaction also leases this labeller's next query
    of the same env for that long (returned as ``next``), saving a round trip per answer.

    Raises:
        NotFound: no such query.  Conflict: already answered, lease expired or never held,
            or the query already has all the answers it wants.
    """
    params: dict[str, Any] = {"me": labeller_id, "query_id": query_id, "now": now}
    if cursor.run(_RELEASE, params).rowcount == 0:
        raise _why_not_held(cursor, params)
    counted = cursor.one(_COUNT_ANSWER, params)
    if counted is None:
        raise Conflict(f"query {query_id} already has all the answers it wants")
    created_at = utcnow()
    answer = {"choice": choice, "seconds": seconds, "created_at": cursor.stamp(created_at)}
    answer_id = cursor.one(_INSERT_ANSWER, params | answer)[0]
    if cursor.dialect == "postgresql":
        # Same lock as server.feed.add_event: feed ids must become visible in order.
        cursor.run(_ADVISORY_LOCK, {"key": FEED_LOCK})
    cursor.run(_INSERT_EVENT, {"env_id": counted[0], "ref_id": answer_id})
    upcoming = None
    if lease_next_seconds is not None:
        upcoming = _lease(cursor, labeller_id, counted[0], lease_next_seconds, now)
    return AnswerPublic(
        id=answer_id,
        query_id=query_id,
        labeller=labeller_name,
        choice=choice,
        seconds=seconds,
        created_at=created_at,
        next=upcoming,
    )


def _why_not_held(cursor: Cursor, params: dict[str, Any]) -> Exception:
    query_id = params["query_id"]
    if cursor.one(_QUERY_EXISTS, params) is None:
        return NotFound(f"no query with id {query_id}")
    answered = cursor.one(_MY_ANSWER, params)
    if answered is not None:
        return Conflict(f"you already answered query {query_id} (answer {answered[0]})")
    lease = cursor.one(_MY_LEASE, params)
    if lease is not None:
        when = datetime.fromtimestamp(lease[0], UTC).isoformat()
        return Conflict(f"your lease on query {query_id} expired at {when}; lease it again")
    return Conflict(f"you do not hold a lease on query {query_id}; lease it first")
