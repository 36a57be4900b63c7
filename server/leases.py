"""Leasing and answering queries: the labelling hot path, as a few prepared SQL statements.

Every lease or answer is one short write transaction of two to five indexed statements, run
through `server.hotpath`. The SQL is portable between SQLite and PostgreSQL (``ON CONFLICT``,
``RETURNING``, ``TRUE``). SQLite serialises writers, so a candidate found is a candidate
leased. PostgreSQL runs leasers in parallel: the candidate is row-locked with
``FOR UPDATE SKIP LOCKED`` (others skip it meanwhile), and the lease is inserted only if a fresh
statement, which sees every lease committed by earlier holders of that lock, still finds room.

Time is passed in as Unix seconds so callers (and tests) decide what "now" is.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from server.errors import Conflict, NotFound
from server.hotpath import SQL, Cursor
from server.models import utcnow
from server.schemas import AnswerPublic, Choice, FragmentRef, QueryLease

_SELECT = """
SELECT q.id, e.name, q.priority, fa.trajectory_id, fa.start, fa.length,
       fb.trajectory_id, fb.start, fb.length, q.run
FROM {source}
JOIN envs e ON e.id = q.env_id
JOIN fragments fa ON fa.id = q.fragment_a_id
JOIN fragments fb ON fb.id = q.fragment_b_id
WHERE q.is_open = TRUE {filters} {condition}
ORDER BY q.priority DESC, q.id
LIMIT 1 {lock}
"""
# The lease this labeller already holds, if any: leasing again renews it.
_HELD_SOURCE = "leases l JOIN queries q ON q.id = l.query_id"
_HELD_CONDITION = "AND l.labeller_id = :me AND l.expires_at > :now"
# Room for this labeller: fewer answers plus other labellers' live leases than it wants.
ROOM = """q.answers_count + (
        SELECT count(*) FROM leases l
        WHERE l.query_id = q.id AND l.expires_at > :now AND l.labeller_id <> :me
      ) < q.answers_wanted"""
NOT_ANSWERED_BY_ME = """NOT EXISTS (
        SELECT 1 FROM answers a
        WHERE a.query_id = q.id AND a.labeller_id = :me AND a.retracted_at IS NULL
      )"""
_CANDIDATE_CONDITION = f"AND {NOT_ANSWERED_BY_ME} AND {ROOM}"
_SKIP_LOCKED = "AND NOT (q.id = ANY(:skip))"


def _select(source: str, condition: str, *, by_env: bool, by_run: bool, lock: str = "") -> SQL:
    filters = ("AND q.env_id = :env_id " if by_env else "") + ("AND q.run = :run" if by_run else "")
    sql = _SELECT.format(source=source, condition=condition, filters=filters, lock=lock)
    return SQL(sql)


_LEASE_SQL = {
    (dialect, by_env, by_run): (
        _select(_HELD_SOURCE, _HELD_CONDITION, by_env=by_env, by_run=by_run),
        _select(
            "queries q",
            _CANDIDATE_CONDITION + (" " + _SKIP_LOCKED if dialect == "postgresql" else ""),
            by_env=by_env,
            by_run=by_run,
            lock="FOR UPDATE OF q SKIP LOCKED" if dialect == "postgresql" else "",
        ),
    )
    for dialect in ("sqlite", "postgresql")
    for by_env in (False, True)
    for by_run in (False, True)
}
# PostgreSQL, when every candidate was skipped as locked: wait for those row locks instead.
_WAITING_SQL = {
    (by_env, by_run): _select(
        "queries q", _CANDIDATE_CONDITION, by_env=by_env, by_run=by_run, lock="FOR UPDATE OF q"
    )
    for by_env in (False, True)
    for by_run in (False, True)
}
_ENV_ID = SQL("SELECT id FROM envs WHERE name = :name")
_UPSERT_LEASE = SQL(
    "INSERT INTO leases (query_id, labeller_id, expires_at) VALUES (:query_id, :me, :expires_at) "
    "ON CONFLICT (query_id, labeller_id) DO UPDATE SET expires_at = excluded.expires_at"
)
# PostgreSQL: insert the lease only if there is still room, judged by this new statement.
_INSERT_LEASE_IF_ROOM = SQL(
    "INSERT INTO leases (query_id, labeller_id, expires_at) "
    f"SELECT q.id, :me, :expires_at FROM queries q WHERE q.id = :query_id AND q.is_open AND {ROOM} "
    "ON CONFLICT (query_id, labeller_id) DO UPDATE SET expires_at = excluded.expires_at "
    "RETURNING query_id"
)
_RELEASE = SQL(
    "DELETE FROM leases WHERE query_id = :query_id AND labeller_id = :me AND expires_at > :now"
)
_COUNT_ANSWER = SQL(
    "UPDATE queries SET answers_count = answers_count + 1, "
    "is_open = (answers_count + 1 < answers_wanted) "
    "WHERE id = :query_id AND is_open = TRUE RETURNING env_id"
)
_INSERT_ANSWER = SQL(
    "INSERT INTO answers (query_id, labeller_id, choice, seconds, created_at) "
    "VALUES (:query_id, :me, :choice, :seconds, :created_at) RETURNING id"
)
_INSERT_EVENT = SQL(
    "INSERT INTO feedback_events (env_id, kind, ref_id, choice) "
    "VALUES (:env_id, 'preference', :ref_id, :choice)"
)

_QUERY_STATE = SQL("SELECT withdrawn_at FROM queries WHERE id = :query_id")
_MY_ANSWER = SQL(
    "SELECT id FROM answers WHERE query_id = :query_id AND labeller_id = :me "
    "AND retracted_at IS NULL"
)
_MY_LEASE = SQL("SELECT expires_at FROM leases WHERE query_id = :query_id AND labeller_id = :me")


async def lease_query(
    *,
    cursor: Cursor,
    labeller_id: int,
    env_name: str | None,
    seconds: float,
    now: float,
    run: str | None = None,
) -> QueryLease | None:
    """Lease the best query for this labeller, or renew the one it already holds.

    The best query is open, not answered by this labeller, has room for another answer once
    others' live leases are counted, and has the highest priority (oldest first among equals);
    with ``env_name`` or ``run``, only that env's or run's queries count.

    Raises:
        NotFound: unknown env.
    """
    env_id = None
    if env_name is not None:
        env = await cursor.one(_ENV_ID, {"name": env_name})
        if env is None:
            raise NotFound(f"unknown env {env_name!r}; register it first with POST /api/v1/envs")
        env_id = env[0]
    return await _lease(cursor, labeller_id, env_id, run, seconds, now, may_wait=True)


async def _lease(
    cursor: Cursor,
    labeller_id: int,
    env_id: int | None,
    run: str | None,
    seconds: float,
    now: float,
    *,
    may_wait: bool = False,
) -> QueryLease | None:
    """The lease itself; ``may_wait`` only where the transaction holds no row lock yet (so
    waiting for another's cannot deadlock)."""
    params: dict[str, Any] = {"me": labeller_id, "now": now, "env_id": env_id, "run": run}
    params["expires_at"] = now + seconds
    held, candidate = _LEASE_SQL[(cursor.dialect, env_id is not None, run is not None)]
    row = await cursor.one(held, params)
    if row is not None:
        await cursor.run(_UPSERT_LEASE, params | {"query_id": row[0]})
        return _as_lease(row, now + seconds)
    if cursor.dialect == "sqlite":
        row = await cursor.one(candidate, params)
        if row is not None:
            await cursor.run(_UPSERT_LEASE, params | {"query_id": row[0]})
        return None if row is None else _as_lease(row, now + seconds)
    skip: list[int] = []
    while True:
        row = await cursor.one(candidate, params | {"skip": skip})
        if row is None and may_wait and not skip:
            # Every candidate is row-locked by labellers leasing it right now. A query that
            # wants several answers may still have room for this one once they commit:
            # "nothing to label" would be wrong, so wait for their (short) transactions.
            waiting = _WAITING_SQL[(env_id is not None, run is not None)]
            row = await cursor.one(waiting, params)
        if row is None:
            return None
        if await cursor.one(_INSERT_LEASE_IF_ROOM, params | {"query_id": row[0]}) is not None:
            return _as_lease(row, now + seconds)
        skip.append(row[0])  # filled by a lease that committed while this statement ran


def _as_lease(row: Any, expires_at: float) -> QueryLease:
    return QueryLease(
        query_id=row[0],
        env=row[1],
        run=row[9],
        fragment_a=FragmentRef(trajectory_id=row[3], start=row[4], length=row[5]),
        fragment_b=FragmentRef(trajectory_id=row[6], start=row[7], length=row[8]),
        priority=row[2],
        expires_at=datetime.fromtimestamp(expires_at, UTC),
    )


async def answer_query(
    *,
    cursor: Cursor,
    labeller_id: int,
    labeller_name: str,
    query_id: int,
    choice: Choice,
    seconds: float,
    now: float,
    lease_next_seconds: float | None = None,
    next_run: str | None = None,
) -> AnswerPublic:
    """Record an answer to a query this labeller holds a live lease on, and announce it.

    With ``lease_next_seconds``, the same transaction also leases this labeller's next query
    of the same env (and of ``next_run``, if given) for that long (returned as ``next``),
    saving a round trip per answer.

    Raises:
        NotFound: no such query.  Conflict: already answered, lease expired or never held,
            query withdrawn, or the query already has all the answers it wants.
    """
    params: dict[str, Any] = {"me": labeller_id, "query_id": query_id, "now": now}
    if await cursor.run(_RELEASE, params) == 0:
        raise await _why_not_held(cursor, params)
    counted = await cursor.one(_COUNT_ANSWER, params)
    if counted is None:
        raise Conflict(f"query {query_id} already has all the answers it wants")
    created_at = utcnow()
    answer = {"choice": choice, "seconds": seconds, "created_at": cursor.stamp(created_at)}
    answer_id = (await cursor.one(_INSERT_ANSWER, params | answer))[0]
    event = {"env_id": counted[0], "ref_id": answer_id, "choice": choice}
    await cursor.run(_INSERT_EVENT, event)
    upcoming = None
    if lease_next_seconds is not None:
        upcoming = await _lease(cursor, labeller_id, counted[0], next_run, lease_next_seconds, now)
    return AnswerPublic(
        id=answer_id,
        query_id=query_id,
        labeller=labeller_name,
        choice=choice,
        seconds=seconds,
        created_at=created_at,
        next=upcoming,
    )


async def _why_not_held(cursor: Cursor, params: dict[str, Any]) -> Exception:
    query_id = params["query_id"]
    state = await cursor.one(_QUERY_STATE, params)
    if state is None:
        return NotFound(f"no query with id {query_id}")
    answered = await cursor.one(_MY_ANSWER, params)
    if answered is not None:
        return Conflict(f"you already answered query {query_id} (answer {answered[0]})")
    if state[0] is not None:
        return Conflict(f"query {query_id} was withdrawn by the trainer; lease another")
    lease = await cursor.one(_MY_LEASE, params)
    if lease is not None:
        when = datetime.fromtimestamp(lease[0], UTC).isoformat()
        return Conflict(f"your lease on query {query_id} expired at {when}; lease it again")
    return Conflict(f"you do not hold a lease on query {query_id}; lease it first")
