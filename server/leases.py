"""Leasing and answering queries: the labelling hot path, as a few prepared SQL statements.

Every lease or answer is one short write transaction of two to five indexed statements, run
through `server.hotpath`. SQLite serialises writers, so a candidate found is a candidate
leased. PostgreSQL runs leasers in parallel: the candidate is row-locked with
``FOR UPDATE SKIP LOCKED`` (others skip it meanwhile), and the lease is inserted only if a fresh
statement, which sees every lease committed by earlier holders of that lock, still finds room.
On PostgreSQL those statements run inside the database, as the functions ``leopard_lease`` and
``leopard_answer`` of migration 0003 (one round trip per call); the functions here run them
on SQLite, and word the refusals on both.

Time is passed in as Unix seconds so callers (and tests) decide what "now" is.
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from server.errors import Conflict, NotFound, Unauthorized
from server.hotpath import SQL, Cursor, Refused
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
LIMIT 1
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


def _select(source: str, condition: str, *, by_env: bool, by_run: bool) -> SQL:
    filters = ("AND q.env_id = :env_id " if by_env else "") + ("AND q.run = :run" if by_run else "")
    return SQL(_SELECT.format(source=source, condition=condition, filters=filters))


# SQLite's lease statements (held, candidate) for each filter.
_LEASE_SQL = {
    (by_env, by_run): (
        _select(_HELD_SOURCE, _HELD_CONDITION, by_env=by_env, by_run=by_run),
        _select("queries q", _CANDIDATE_CONDITION, by_env=by_env, by_run=by_run),
    )
    for by_env in (False, True)
    for by_run in (False, True)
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

# PostgreSQL: the whole call, one statement (migration 0003); rows laid out as _SELECT's.
_LEASE_CALL = SQL(
    "SELECT * FROM leopard_lease(:me::integer, :env::text, :run::text, :now::float8, "
    ":expires_at::float8, :token::text, :stamp::timestamp)"
)
_ANSWER_CALL = SQL(
    "SELECT * FROM leopard_answer(:me::integer, :query_id::integer, :choice::text, "
    ":seconds::float8, :created_at::timestamp, :now::float8, :next_expires_at::float8, "
    ":next_run::text, :token::text)"
)
_REFUSALS = {"LP401": "token", "LP404": "env", "LP409": "full"}


class TokenRefused(Unauthorized):
    """The token the gate left to this call to check (`server.gate`) is no longer valid;
    nothing was done."""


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
    token_digest: str | None = None,
) -> QueryLease | None:
    """Lease the best query for this labeller, or renew the one it already holds.

    The best query is open, not answered by this labeller, has room for another answer once
    others' live leases are counted, and has the highest priority (oldest first among equals);
    with ``env_name`` or ``run``, only that env's or run's queries count. ``token_digest``:
    a token to check first, in the same statement (PostgreSQL; see `server.gate`).

    Raises:
        NotFound: unknown env.  TokenRefused: ``token_digest`` is revoked or expired.
    """
    unknown = NotFound(f"unknown env {env_name!r}; register it first with POST /api/v1/envs")
    if cursor.dialect == "postgresql":
        params = {"me": labeller_id, "env": env_name, "run": run, "now": now}
        params |= {"token": token_digest, "stamp": cursor.stamp(utcnow())}
        try:
            row = await cursor.one(_LEASE_CALL, params | {"expires_at": now + seconds})
        except Refused as refused:
            raise _refusal(refused, {"env": unknown}) from None
        return None if row is None else _as_lease(row, now + seconds)
    env_id = None
    if env_name is not None:
        env = await cursor.one(_ENV_ID, {"name": env_name})
        if env is None:
            raise unknown
        env_id = env[0]
    return await _lease(cursor, labeller_id, env_id, run, seconds, now)


async def _lease(
    cursor: Cursor,
    labeller_id: int,
    env_id: int | None,
    run: str | None,
    seconds: float,
    now: float,
) -> QueryLease | None:
    """The lease itself (SQLite, whose single writer makes a candidate found one leased)."""
    params: dict[str, Any] = {"me": labeller_id, "now": now, "env_id": env_id, "run": run}
    params["expires_at"] = now + seconds
    held, candidate = _LEASE_SQL[(env_id is not None, run is not None)]
    row = await cursor.one(held, params)
    if row is None:
        row = await cursor.one(candidate, params)
    if row is not None:
        await cursor.run(_UPSERT_LEASE, params | {"query_id": row[0]})
    return None if row is None else _as_lease(row, now + seconds)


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
    token_digest: str | None = None,
) -> AnswerPublic:
    """Record an answer to a query this labeller holds a live lease on, and announce it.

    With ``lease_next_seconds``, the same transaction also leases this labeller's next query
    of the same env (and of ``next_run``, if given) for that long (returned as ``next``),
    saving a round trip per answer. ``token_digest`` as for `lease_query`.

    Raises:
        NotFound: no such query.  Conflict: already answered, lease expired or never held,
            query withdrawn, or the query already has all the answers it wants.
        TokenRefused: ``token_digest`` is revoked or expired.
    """
    params: dict[str, Any] = {"me": labeller_id, "query_id": query_id, "now": now}
    full = Conflict(f"query {query_id} already has all the answers it wants")
    created_at = utcnow()
    answer = {"choice": choice, "seconds": seconds, "created_at": cursor.stamp(created_at)}
    if cursor.dialect == "postgresql":
        next_expires_at = None if lease_next_seconds is None else now + lease_next_seconds
        call = params | answer | {"next_run": next_run, "next_expires_at": next_expires_at}
        try:
            row = await cursor.one(_ANSWER_CALL, call | {"token": token_digest})
        except Refused as refused:
            raise _refusal(refused, {"full": full}) from None
        if row is None:
            raise await _why_not_held(cursor, params)
        answer_id = row[0]
        upcoming = None
        if row[1] is not None and next_expires_at is not None:
            upcoming = _as_lease(row[1:], next_expires_at)
    else:
        answer_id, upcoming = await _answer_here(
            cursor, params | answer, full, lease_next_seconds, next_run
        )
    return AnswerPublic(
        id=answer_id,
        query_id=query_id,
        labeller=labeller_name,
        choice=choice,
        seconds=seconds,
        created_at=created_at,
        next=upcoming,
    )


async def _answer_here(
    cursor: Cursor,
    params: dict[str, Any],
    full: Conflict,
    lease_next_seconds: float | None,
    next_run: str | None,
) -> tuple[int, QueryLease | None]:
    """The answer's statements (SQLite): its id and the next lease, if asked for."""
    if await cursor.run(_RELEASE, params) == 0:
        raise await _why_not_held(cursor, params)
    counted = await cursor.one(_COUNT_ANSWER, params)
    if counted is None:
        raise full
    answer_id = (await cursor.one(_INSERT_ANSWER, params))[0]
    event = {"env_id": counted[0], "ref_id": answer_id, "choice": params["choice"]}
    await cursor.run(_INSERT_EVENT, event)
    upcoming = None
    if lease_next_seconds is not None:
        me, now = params["me"], params["now"]
        upcoming = await _lease(cursor, me, counted[0], next_run, lease_next_seconds, now)
    return answer_id, upcoming


def _refusal(refused: Refused, errors: dict[str, Exception]) -> Exception:
    """The error for a server-side function's refusal (its SQLSTATE, migration 0003)."""
    kind = _REFUSALS.get(refused.sqlstate)
    if kind == "token":
        return TokenRefused("token revoked or expired")
    if kind in errors:
        return errors[kind]
    return RuntimeError(f"unexpected refusal {refused.sqlstate} from the database")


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
