"""Data access for envs, trajectories, demonstrations, rankings and runs.

Every function is keyword-only and takes the request's ``session``; the caller commits. Errors
are `server.errors` exceptions whose message names the problem; raising one before commit
means nothing is stored.
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server import convert
from server.arrays import EnvArraySpec
from server.blobs import digest, store_blob
from server.errors import BadRequest, Conflict, NotFound, Unprocessable
from server.feed import add_event
from server.models import Blob, Demonstration, Env, Ranking, Run, Trajectory, utcnow
from server.schemas import (
    DemonstrationPublic,
    EnvCreate,
    EnvPublic,
    RankingPublic,
    RunPublic,
    RunUpdate,
    TrajectoryPublic,
)

POLARITIES = ("positive", "negative")


def get_env_row(*, session: Session, name: str) -> Env:
    """The env called ``name``. Raises NotFound (404) naming it if unknown."""
    row = session.scalar(select(Env).where(Env.name == name))
    if row is None:
        raise NotFound(f"unknown env {name!r}; register it first with POST /api/v1/envs")
    return row


def env_spec(row: Env) -> EnvArraySpec:
    return EnvArraySpec.model_validate(row.spec)


def create_env(*, session: Session, env: EnvCreate) -> tuple[EnvPublic, bool]:
    """Register ``env``; the same definition again returns the existing one (created=False).

    Raises:
        Conflict: the name is taken by a different definition.
    """
    existing = session.scalar(select(Env).where(Env.name == env.name))
    if existing is not None:
        public = convert.env(existing)
        mine = public.model_dump(exclude={"id", "created_at"})
        if mine != env.model_dump():
            raise Conflict(f"env {env.name!r} is already registered with another definition")
        return public, False
    row = Env(
        name=env.name,
        gym_id=env.gym_id,
        kwargs=env.kwargs,
        horizon=env.horizon,
        fragment_length=env.fragment_length,
        spec=env.array_spec().model_dump(),
    )
    session.add(row)
    session.flush()
    return convert.env(row), True


def list_envs(*, session: Session) -> list[EnvPublic]:
    return [convert.env(row) for row in session.scalars(select(Env).order_by(Env.id))]


def create_trajectory(
    *,
    session: Session,
    env_name: str,
    canonical: bytes,
    length: int,
    run: str | None = None,
    iteration: int | None = None,
    policy_checkpoint: str | None = None,
    idempotency_key: str | None = None,
) -> tuple[TrajectoryPublic, bool]:
    """Store an agent trajectory (``canonical`` from `validated_npz`); return it and whether
    it is new. A repeated ``idempotency_key`` with the same content returns the first upload.

    Raises:
        NotFound: unknown env.  Conflict: the key was used for a different upload.
    """
    env = get_env_row(session=session, name=env_name)
    if idempotency_key is not None:
        existing = session.scalar(
            select(Trajectory).where(Trajectory.idempotency_key == idempotency_key)
        )
        if existing is not None:
            public = convert.trajectory(session, existing, env.name)
            same = (public.env, public.run, public.iteration) == (env.name, run, iteration)
            if not same or public.sha256 != digest(canonical):
                raise Conflict(f"idempotency key {idempotency_key!r} was used for another upload")
            return public, False
    blob = store_blob(session=session, data=canonical)
    row = Trajectory(
        env_id=env.id,
        run=run,
        iteration=iteration,
        policy_checkpoint=policy_checkpoint,
        length=length,
        blob_id=blob.id,
        idempotency_key=idempotency_key,
    )
    session.add(row)
    session.flush()
    return convert.trajectory(session, row, env.name), True


def _trajectory_row(session: Session, trajectory_id: int) -> tuple[Trajectory, str]:
    row = session.execute(
        select(Trajectory, Env.name)
        .join(Env, Env.id == Trajectory.env_id)
        .where(Trajectory.id == trajectory_id)
    ).first()
    if row is None:
        raise NotFound(f"no trajectory with id {trajectory_id}")
    return row[0], row[1]


def get_trajectory(*, session: Session, trajectory_id: int) -> TrajectoryPublic:
    row, env_name = _trajectory_row(session, trajectory_id)
    return convert.trajectory(session, row, env_name)


def blob_bytes(*, session: Session, blob_id: int) -> bytes:
    return session.execute(select(Blob.data).where(Blob.id == blob_id)).scalar_one()


def trajectory_arrays(*, session: Session, trajectory_id: int) -> bytes:
    row, _env = _trajectory_row(session, trajectory_id)
    return blob_bytes(session=session, blob_id=row.blob_id)


def create_demonstration(
    *,
    session: Session,
    env_name: str,
    polarity: str,
    canonical: bytes,
    length: int,
    uploader_id: int,
    note: str = "",
) -> DemonstrationPublic:
    """Store a demonstration (``canonical`` from `validated_npz`) and announce it on the feed."""
    if polarity not in POLARITIES:
        raise BadRequest(f"polarity must be 'positive' or 'negative', got {polarity!r}")
    env = get_env_row(session=session, name=env_name)
    blob = store_blob(session=session, data=canonical)
    row = Demonstration(
        env_id=env.id,
        polarity=polarity,
        uploader_id=uploader_id,
        note=note,
        length=length,
        blob_id=blob.id,
    )
    session.add(row)
    session.flush()
    add_event(session=session, env_id=env.id, kind="demonstration", ref_id=row.id)
    return convert.demonstration(session, row, env.name)


def _live_demonstration(session: Session, demonstration_id: int) -> tuple[Demonstration, str]:
    row = session.execute(
        select(Demonstration, Env.name)
        .join(Env, Env.id == Demonstration.env_id)
        .where(Demonstration.id == demonstration_id, Demonstration.deleted_at.is_(None))
    ).first()
    if row is None:
        raise NotFound(f"no demonstration with id {demonstration_id}")
    return row[0], row[1]


def get_demonstration(*, session: Session, demonstration_id: int) -> DemonstrationPublic:
    row, env_name = _live_demonstration(session, demonstration_id)
    return convert.demonstration(session, row, env_name)


def demonstration_arrays(*, session: Session, demonstration_id: int) -> bytes:
    row, _env = _live_demonstration(session, demonstration_id)
    return blob_bytes(session=session, blob_id=row.blob_id)


def list_demonstrations(
    *, session: Session, env_name: str, polarity: str | None = None
) -> list[DemonstrationPublic]:
    env = get_env_row(session=session, name=env_name)
    statement = select(Demonstration).where(
        Demonstration.env_id == env.id, Demonstration.deleted_at.is_(None)
    )
    if polarity is not None:
        statement = statement.where(Demonstration.polarity == polarity)
    rows = session.scalars(statement.order_by(Demonstration.id)).all()
    return convert.demonstrations(session, rows, env.name)


def delete_demonstration(*, session: Session, demonstration_id: int, actor_id: int) -> None:
    """Mark a demonstration deleted; a current ranking holding it is superseded without it."""
    row, _env_name = _live_demonstration(session, demonstration_id)
    row.deleted_at = utcnow()
    add_event(session=session, env_id=row.env_id, kind="demonstration_deleted", ref_id=row.id)
    current = _current_ranking(session, row.env_id, row.polarity)
    if current is not None and any(row.id in tier for tier in current.tiers):
        tiers = [[i for i in tier if i != row.id] for tier in current.tiers]
        _insert_ranking(session, row.env_id, row.polarity, [t for t in tiers if t], actor_id)


def _current_ranking(session: Session, env_id: int, polarity: str) -> Ranking | None:
    return session.scalar(
        select(Ranking)
        .where(Ranking.env_id == env_id, Ranking.polarity == polarity)
        .order_by(Ranking.id.desc())
        .limit(1)
    )


def _insert_ranking(
    session: Session, env_id: int, polarity: str, tiers: list[list[int]], author_id: int
) -> Ranking:
    row = Ranking(env_id=env_id, polarity=polarity, tiers=tiers, author_id=author_id)
    session.add(row)
    session.flush()
    add_event(session=session, env_id=env_id, kind="ranking", ref_id=row.id)
    return row


def _check_tiers(session: Session, env: Env, polarity: str, tiers: list[list[int]]) -> None:
    seen: set[int] = set()
    for index, tier in enumerate(tiers):
        if not tier:
            raise Unprocessable(f"ranking tier {index} is empty")
        for demonstration_id in tier:
            if demonstration_id in seen:
                raise Unprocessable(
                    f"demonstration {demonstration_id} appears twice in the ranking"
                )
            seen.add(demonstration_id)
    found = set(
        session.scalars(
            select(Demonstration.id).where(
                Demonstration.id.in_(seen),
                Demonstration.env_id == env.id,
                Demonstration.polarity == polarity,
                Demonstration.deleted_at.is_(None),
            )
        )
    )
    foreign = sorted(seen - found)
    if foreign:
        raise Unprocessable(f"ids {foreign} are not {polarity} demonstrations of env {env.name!r}")


def put_ranking(
    *, session: Session, env_name: str, polarity: str, tiers: list[list[int]], author_id: int
) -> RankingPublic:
    """Store a new ranking, superseding (not deleting) the previous one."""
    if polarity not in POLARITIES:
        raise NotFound(f"polarity must be 'positive' or 'negative', got {polarity!r}")
    env = get_env_row(session=session, name=env_name)
    _check_tiers(session, env, polarity, tiers)
    row = _insert_ranking(session, env.id, polarity, tiers, author_id)
    return convert.ranking(session, row, env.name)


def get_ranking(*, session: Session, env_name: str, polarity: str) -> RankingPublic | None:
    if polarity not in POLARITIES:
        raise NotFound(f"polarity must be 'positive' or 'negative', got {polarity!r}")
    env = get_env_row(session=session, name=env_name)
    row = _current_ranking(session, env.id, polarity)
    return None if row is None else convert.ranking(session, row, env.name)


def put_run(*, session: Session, name: str, update: RunUpdate) -> RunPublic:
    """Create or replace run ``name``'s state."""
    env = get_env_row(session=session, name=update.env)
    row = session.scalar(select(Run).where(Run.name == name))
    now = utcnow()
    if row is None:
        row = Run(name=name, env_id=env.id, created_at=now)
        session.add(row)
    elif row.env_id != env.id:
        raise Conflict(f"run {name!r} belongs to another env")
    row.phase, row.iteration, row.progress = update.phase, update.iteration, update.progress
    row.metrics, row.checkpoint = update.metrics, update.checkpoint
    row.updated_at = now
    session.flush()
    return convert.run(row, env.name)


def get_run(*, session: Session, name: str) -> RunPublic:
    row = session.execute(
        select(Run, Env.name).join(Env, Env.id == Run.env_id).where(Run.name == name)
    ).first()
    if row is None:
        raise NotFound(f"no run named {name!r}")
    return convert.run(row[0], row[1])


def list_runs(*, session: Session, env_name: str | None = None) -> list[RunPublic]:
    statement = select(Run, Env.name).join(Env, Env.id == Run.env_id).order_by(Run.id)
    if env_name is not None:
        statement = statement.where(Run.env_id == get_env_row(session=session, name=env_name).id)
    return [convert.run(run, env) for run, env in session.execute(statement)]
