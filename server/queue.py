"""Queries: pairs of fragments the trainer asks labellers to compare; their priorities,
withdrawal and the queue as a labeller sees it (leasing and answering: `server.leases`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import Select, delete, select, text, update
from sqlalchemy.orm import Session

from server.crud import get_env_row
from server.errors import Conflict, NotFound, Unprocessable
from server.leases import NOT_ANSWERED_BY_ME, ROOM
from server.models import Env, Fragment, Lease, Query, Trajectory, utcnow
from server.schemas import (
    FragmentRef,
    QueryCreate,
    QueryPublic,
    QueryUpdate,
    QueryUpdateResult,
    QueueStats,
    TaskQueue,
)

_FA = Fragment.__table__.alias("fa")
_FB = Fragment.__table__.alias("fb")
_FRAGMENT_COLUMNS = (
    _FA.c.trajectory_id,
    _FA.c.start,
    _FA.c.length,
    _FB.c.trajectory_id,
    _FB.c.start,
    _FB.c.length,
)
QUEUE_LOCK = 0x1E0BA2E  # serialises bulk updates on PostgreSQL (they lock many rows)


def _with_fragments(statement: Select[Any]) -> Select[Any]:
    return (
        statement.join(Env, Env.id == Query.env_id)
        .join(_FA, _FA.c.id == Query.fragment_a_id)
        .join(_FB, _FB.c.id == Query.fragment_b_id)
    )


def _public(query: Query, env_name: str, refs: Sequence[int]) -> QueryPublic:
    return QueryPublic(
        id=query.id,
        env=env_name,
        run=query.run,
        fragment_a=FragmentRef(trajectory_id=refs[0], start=refs[1], length=refs[2]),
        fragment_b=FragmentRef(trajectory_id=refs[3], start=refs[4], length=refs[5]),
        priority=query.priority,
        answers_wanted=query.answers_wanted,
        answers_count=query.answers_count,
        is_open=query.is_open,
        withdrawn=query.withdrawn_at is not None,
        created_at=query.created_at,
    )


def _fragment_id(session: Session, env: Env, name: str, fragment: FragmentRef) -> int:
    trajectory = session.execute(
        select(Trajectory.env_id, Trajectory.length).where(Trajectory.id == fragment.trajectory_id)
    ).first()
    if trajectory is None or trajectory.env_id != env.id:
        raise NotFound(
            f"{name}: trajectory {fragment.trajectory_id} is not a trajectory of env {env.name!r}"
        )
    end = fragment.start + fragment.length
    if end > trajectory.length:
        raise Unprocessable(
            f"{name}: steps {fragment.start}..{end} exceed trajectory "
            f"{fragment.trajectory_id}'s {trajectory.length} steps"
        )
    key = (Fragment.trajectory_id == fragment.trajectory_id, Fragment.start == fragment.start)
    found = session.scalar(select(Fragment.id).where(*key, Fragment.length == fragment.length))
    if found is not None:
        return found
    row = Fragment(**fragment.model_dump())
    session.add(row)
    session.flush()
    return row.id


def create_query(
    *, session: Session, body: QueryCreate, default_answers: int
) -> tuple[QueryPublic, bool]:
    """Store a query (or return the one made with the same idempotency key)."""
    env = get_env_row(session=session, name=body.env)
    if body.idempotency_key is not None:
        existing = session.scalar(
            select(Query).where(Query.idempotency_key == body.idempotency_key)
        )
        if existing is not None:
            public = get_query(session=session, query_id=existing.id)
            if (public.env, public.fragment_a, public.fragment_b) != (
                body.env,
                body.fragment_a,
                body.fragment_b,
            ):
                raise Conflict(
                    f"idempotency key {body.idempotency_key!r} was used for another query"
                )
            return public, False
    fragment_a = _fragment_id(session, env, "fragment_a", body.fragment_a)
    fragment_b = _fragment_id(session, env, "fragment_b", body.fragment_b)
    run = body.run
    if run is None:
        run = session.scalar(
            select(Trajectory.run).where(Trajectory.id == body.fragment_a.trajectory_id)
        )
    query = Query(
        env_id=env.id,
        run=run,
        fragment_a_id=fragment_a,
        fragment_b_id=fragment_b,
        priority=body.priority,
        answers_wanted=body.answers_wanted or default_answers,
        answers_count=0,
        is_open=True,
        idempotency_key=body.idempotency_key,
    )
    session.add(query)
    session.flush()
    refs = (*body.fragment_a.model_dump().values(), *body.fragment_b.model_dump().values())
    return _public(query, env.name, refs), True


def get_query(*, session: Session, query_id: int) -> QueryPublic:
    row = session.execute(
        _with_fragments(select(Query, Env.name, *_FRAGMENT_COLUMNS)).where(Query.id == query_id)
    ).first()
    if row is None:
        raise NotFound(f"no query with id {query_id}")
    return _public(row[0], row[1], row[2:])


def list_queries(
    *,
    session: Session,
    env_name: str,
    run: str | None = None,
    open_only: bool = True,
    after: int = 0,
    limit: int = 500,
) -> list[QueryPublic]:
    """An env's queries with id above ``after``, oldest first (only open ones by default)."""
    env = get_env_row(session=session, name=env_name)
    statement = _with_fragments(select(Query, Env.name, *_FRAGMENT_COLUMNS)).where(
        Query.env_id == env.id, Query.id > after
    )
    if run is not None:
        statement = statement.where(Query.run == run)
    if open_only:
        statement = statement.where(Query.is_open.is_(True))
    rows = session.execute(statement.order_by(Query.id).limit(limit)).all()
    return [_public(row[0], row[1], row[2:]) for row in rows]


def update_queries(*, session: Session, body: QueryUpdate) -> QueryUpdateResult:
    """Set priorities of open queries and withdraw open queries, all or nothing.

    A query that is no longer open (fully answered, or withdrawn before) is left alone and
    listed in ``not_open``. Withdrawing removes the query's leases, so a holder's later
    answer is refused (409, "withdrawn").

    Raises:
        NotFound: an id names no query.  Unprocessable: an id is both re-scored and withdrawn.
    """
    priorities = {item.id: item.priority for item in body.priorities}
    withdraw = set(body.withdraw)
    both = sorted(withdraw & set(priorities))
    if both:
        raise Unprocessable(f"queries {both} are both re-scored and withdrawn; choose one")
    ids = set(priorities) | withdraw
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": QUEUE_LOCK})
    # Leases first, then queries: the order answers lock them in, so no deadlock.
    if withdraw:
        session.execute(delete(Lease).where(Lease.query_id.in_(withdraw)))
    rows_known = session.execute(
        select(Query.id, Query.is_open).where(Query.id.in_(ids)).with_for_update()
    ).all()
    known: dict[int, bool] = {query_id: is_open for query_id, is_open in rows_known}
    missing = sorted(ids - set(known))
    if missing:
        raise NotFound(f"no queries with ids {missing}")
    open_ids = {query_id for query_id, is_open in known.items() if is_open}
    rescored = sorted(open_ids & set(priorities))
    if rescored:
        rows = [{"id": query_id, "priority": priorities[query_id]} for query_id in rescored]
        session.execute(update(Query), rows)
    withdrawn = sorted(open_ids & withdraw)
    if withdrawn:
        session.execute(
            update(Query)
            .where(Query.id.in_(withdrawn))
            .values(is_open=False, withdrawn_at=utcnow())
            .execution_options(synchronize_session=False)
        )
    return QueryUpdateResult(
        reprioritised=rescored, withdrawn=withdrawn, not_open=sorted(ids - open_ids)
    )


_STATS = f"""
SELECT e.name, q.run, count(*),
  sum(CASE WHEN {NOT_ANSWERED_BY_ME} AND {ROOM} THEN 1 ELSE 0 END),
  sum(CASE WHEN EXISTS (
        SELECT 1 FROM leases l
        WHERE l.query_id = q.id AND l.expires_at > :now AND l.labeller_id <> :me
      ) THEN 1 ELSE 0 END)
FROM queries q JOIN envs e ON e.id = q.env_id
WHERE q.is_open = TRUE {{env_filter}}
GROUP BY e.name, q.run
ORDER BY e.name, q.run
"""


def queue_stats(
    *, session: Session, labeller_id: int, now: float, env_name: str | None = None
) -> QueueStats:
    """Every (env, run) with open queries: how many, how many this labeller could lease now,
    and how many are under another labeller's live lease."""
    params: dict[str, Any] = {"me": labeller_id, "now": now}
    env_filter = ""
    if env_name is not None:
        params["env_id"] = get_env_row(session=session, name=env_name).id
        env_filter = "AND q.env_id = :env_id"
    rows = session.execute(text(_STATS.format(env_filter=env_filter)), params).all()
    tasks = [
        TaskQueue(env=env, run=run, open=total, available=int(free), leased_by_others=int(held))
        for env, run, total, free, held in rows
    ]
    return QueueStats(tasks=tasks)
