"""Queries: pairs of fragments the trainer asks labellers to compare (leasing and answering
live in `server.leases`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from sqlalchemy import Select, select
from sqlalchemy.orm import Session

from server.crud import get_env_row
from server.errors import Conflict, NotFound, Unprocessable
from server.models import Env, Fragment, Query, Trajectory
from server.schemas import (
    FragmentRef,
    QueryCreate,
    QueryPublic,
)

_FA = Fragment.__table__.alias("fa")
_FB = Fragment.__table__.alias("fb")
_QUERY_COLUMNS = (
    Query.id,
    Env.name,
    Query.priority,
    _FA.c.trajectory_id,
    _FA.c.start,
    _FA.c.length,
    _FB.c.trajectory_id,
    _FB.c.start,
    _FB.c.length,
)


def _with_fragments(statement: Select[Any]) -> Select[Any]:
    return (
        statement.join(Env, Env.id == Query.env_id)
        .join(_FA, _FA.c.id == Query.fragment_a_id)
        .join(_FB, _FB.c.id == Query.fragment_b_id)
    )


def _fragments(row: Sequence[Any]) -> tuple[FragmentRef, FragmentRef]:
    a = FragmentRef(trajectory_id=row[3], start=row[4], length=row[5])
    b = FragmentRef(trajectory_id=row[6], start=row[7], length=row[8])
    return a, b


def _fragment_id(session: Session, env: Env, name: str, fragment: FragmentRef) -> int:
    trajectory = session.execute(
        select(Trajectory.env_id, Trajectory.length).where(Trajectory.id == fragment.trajectory_id)
    ).first()
    if trajectory is None or trajectory.env_id != env.id:
        raise Unprocessable(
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


def _public(query: Query, env_name: str, a: FragmentRef, b: FragmentRef) -> QueryPublic:
    return QueryPublic(
        id=query.id,
        env=env_name,
        fragment_a=a,
        fragment_b=b,
        priority=query.priority,
        answers_wanted=query.answers_wanted,
        answers_count=query.answers_count,
        created_at=query.created_at,
    )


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
    query = Query(
        env_id=env.id,
        fragment_a_id=_fragment_id(session, env, "fragment_a", body.fragment_a),
        fragment_b_id=_fragment_id(session, env, "fragment_b", body.fragment_b),
        priority=body.priority,
        answers_wanted=body.answers_wanted or default_answers,
        answers_count=0,
        is_open=True,
        idempotency_key=body.idempotency_key,
    )
    session.add(query)
    session.flush()
    return _public(query, env.name, body.fragment_a, body.fragment_b), True


def get_query(*, session: Session, query_id: int) -> QueryPublic:
    row = session.execute(
        _with_fragments(select(Query, *_QUERY_COLUMNS[1:])).where(Query.id == query_id)
    ).first()
    if row is None:
        raise NotFound(f"no query with id {query_id}")
    a, b = _fragments(row)
    return _public(row[0], row[1], a, b)
