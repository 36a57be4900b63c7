"""Turn ORM rows into the public response models of `server.schemas`."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.arrays import EnvArraySpec
from server.models import Blob, Demonstration, Env, Labeller, Ranking, Run, Trajectory
from server.schemas import (
    DemonstrationPublic,
    EnvPublic,
    RankingPublic,
    RunPublic,
    TrajectoryPublic,
)


def env(row: Env) -> EnvPublic:
    spec = EnvArraySpec.model_validate(row.spec)
    return EnvPublic(
        id=row.id,
        name=row.name,
        gym_id=row.gym_id,
        entry_point=row.entry_point,
        env_package=row.env_package,
        kwargs=row.kwargs,
        task=row.task,
        render_path=row.render_path,  # type: ignore[arg-type]
        fragment_length=row.fragment_length,
        created_at=row.created_at,
        **spec.model_dump(),
    )


def _blob_digest(session: Session, blob_id: int) -> tuple[str, int]:
    row = session.execute(select(Blob.sha256, Blob.size).where(Blob.id == blob_id)).one()
    return row[0], row[1]


def trajectory(session: Session, row: Trajectory, env_name: str) -> TrajectoryPublic:
    sha256, size = _blob_digest(session, row.blob_id)
    return TrajectoryPublic(
        id=row.id,
        env=env_name,
        run=row.run,
        iteration=row.iteration,
        policy_checkpoint=row.policy_checkpoint,
        length=row.length,
        sha256=sha256,
        size_bytes=size,
        created_at=row.created_at,
    )


def _names(session: Session, labeller_ids: set[int]) -> dict[int, str]:
    rows = session.execute(select(Labeller.id, Labeller.name).where(Labeller.id.in_(labeller_ids)))
    return {labeller_id: name for labeller_id, name in rows.all()}


def demonstrations(
    session: Session, rows: Sequence[Demonstration], env_name: str
) -> list[DemonstrationPublic]:
    """Many demonstrations at once: two lookups in all, not two per row."""
    names = _names(session, {row.uploader_id for row in rows})
    blob_ids = {row.blob_id for row in rows}
    digest_rows = session.execute(select(Blob.id, Blob.sha256).where(Blob.id.in_(blob_ids))).all()
    digests: dict[int, str] = {blob_id: sha256 for blob_id, sha256 in digest_rows}
    return [
        DemonstrationPublic(
            id=row.id,
            env=env_name,
            polarity=row.polarity,  # type: ignore[arg-type]
            uploader=names[row.uploader_id],
            note=row.note,
            length=row.length,
            true_return=row.true_return,
            source_trajectory_id=row.source_trajectory_id,
            source_start=row.source_start,
            sha256=digests[row.blob_id],
            created_at=row.created_at,
        )
        for row in rows
    ]


def demonstration(session: Session, row: Demonstration, env_name: str) -> DemonstrationPublic:
    return demonstrations(session, [row], env_name)[0]


def rankings(session: Session, rows: Sequence[Ranking], env_name: str) -> list[RankingPublic]:
    """Many rankings at once, with one lookup of their authors."""
    names = _names(session, {row.author_id for row in rows})
    return [
        RankingPublic(
            id=row.id,
            env=env_name,
            polarity=row.polarity,  # type: ignore[arg-type]
            tiers=row.tiers,
            author=names[row.author_id],
            created_at=row.created_at,
        )
        for row in rows
    ]


def ranking(session: Session, row: Ranking, env_name: str) -> RankingPublic:
    return rankings(session, [row], env_name)[0]


def run(row: Run, env_name: str) -> RunPublic:
    return RunPublic(
        name=row.name,
        env=env_name,
        phase=row.phase,
        iteration=row.iteration,
        progress=row.progress,
        metrics=row.metrics,
        checkpoint=row.checkpoint,
        message=row.message,
        answers_needed=row.answers_needed,
        created_at=row.created_at,
        updated_at=row.updated_at,
    )
