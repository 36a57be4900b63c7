"""Export one environment's whole feedback as a zip of JSON plus npz arrays.

Rows are renumbered 1..n inside the archive (ids are per-database), times are kept, and zip
entries carry a fixed timestamp, so exporting an imported env gives back the same bytes
(`server.importer` reads it back). Leases are transient and are not exported.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Callable
from datetime import datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from server import convert
from server.errors import Unprocessable
from server.models import (
    Answer,
    Blob,
    Demonstration,
    Env,
    FeedbackEvent,
    Fragment,
    Labeller,
    Query,
    Ranking,
    Run,
    Trajectory,
)

FORMAT = 2  # 1: before answer history, query runs and env tasks; still read
MANIFEST = "leopard-export.json"
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
# Which exported table each feed event kind points into.
EVENT_TABLES = {
    "preference": "answers",
    "preference_retracted": "answers",
    "demonstration": "demonstrations",
    "demonstration_deleted": "demonstrations",
    "ranking": "rankings",
}


class ArchiveError(Unprocessable):
    """The archive is not one this server wrote (or it was altered)."""


def iso(value: datetime | None) -> str | None:
    return None if value is None else value.isoformat()


def _ordered(session: Session, model: Any, *where: Any) -> list[Any]:
    return list(session.scalars(select(model).where(*where).order_by(model.id)))


class _Exporter:
    """Loads one env's rows and writes them with archive-local ids."""

    def __init__(self, session: Session, env: Env) -> None:
        self.env = env
        labellers = session.execute(select(Labeller.id, Labeller.name, Labeller.role)).all()
        self.names: dict[int, str] = {labeller_id: name for labeller_id, name, _role in labellers}
        self.roles: dict[str, str] = {name: role for _id, name, role in labellers}
        self.rows = {
            "trajectories": _ordered(session, Trajectory, Trajectory.env_id == env.id),
            "queries": _ordered(session, Query, Query.env_id == env.id),
            "demonstrations": _ordered(session, Demonstration, Demonstration.env_id == env.id),
            "rankings": _ordered(session, Ranking, Ranking.env_id == env.id),
            "runs": _ordered(session, Run, Run.env_id == env.id),
        }
        query_ids = [query.id for query in self.rows["queries"]]
        self.rows["answers"] = _ordered(session, Answer, Answer.query_id.in_(query_ids))
        self.events = list(
            session.scalars(
                select(FeedbackEvent)
                .where(FeedbackEvent.env_id == env.id)
                .order_by(FeedbackEvent.seq, FeedbackEvent.id)
            )
        )
        joined = select(Fragment).join(Trajectory).where(Trajectory.env_id == env.id)
        self.fragments = {row.id: row for row in session.scalars(joined)}
        blob_ids = {row.blob_id for row in self.rows["trajectories"] + self.rows["demonstrations"]}
        blobs = session.scalars(select(Blob).where(Blob.id.in_(blob_ids)))
        self.blobs = {blob.id: blob for blob in blobs}
        self.local = {
            table: {row.id: index for index, row in enumerate(rows, start=1)}
            for table, rows in self.rows.items()
        }

    def _fragment(self, fragment_id: int) -> dict[str, int]:
        row = self.fragments[fragment_id]
        trajectory = self.local["trajectories"][row.trajectory_id]
        return {"trajectory": trajectory, "start": row.start, "length": row.length}

    def trajectory(self, t: Trajectory) -> dict[str, Any]:
        return {
            "run": t.run,
            "iteration": t.iteration,
            "policy_checkpoint": t.policy_checkpoint,
            "length": t.length,
            "sha256": self.blobs[t.blob_id].sha256,
            "idempotency_key": t.idempotency_key,
            "created_at": iso(t.created_at),
        }

    def query(self, q: Query) -> dict[str, Any]:
        return {
            "fragment_a": self._fragment(q.fragment_a_id),
            "fragment_b": self._fragment(q.fragment_b_id),
            "priority": q.priority,
            "run": q.run,
            "withdrawn_at": iso(q.withdrawn_at),
            "answers_wanted": q.answers_wanted,
            "idempotency_key": q.idempotency_key,
            "created_at": iso(q.created_at),
        }

    def answer(self, a: Answer) -> dict[str, Any]:
        return {
            "query": self.local["queries"][a.query_id],
            "labeller": self.names[a.labeller_id],
            "choice": a.choice,
            "seconds": a.seconds,
            "created_at": iso(a.created_at),
            "updated_at": iso(a.updated_at),
            "retracted_at": iso(a.retracted_at),
            "consumed_run": a.consumed_run,
            "consumed_iteration": a.consumed_iteration,
            "consumed_at": iso(a.consumed_at),
        }

    def demonstration(self, d: Demonstration) -> dict[str, Any]:
        return {
            "polarity": d.polarity,
            "uploader": self.names[d.uploader_id],
            "note": d.note,
            "length": d.length,
            "true_return": d.true_return,
            "source_trajectory": (
                None
                if d.source_trajectory_id is None
                else self.local["trajectories"][d.source_trajectory_id]
            ),
            "source_start": d.source_start,
            "sha256": self.blobs[d.blob_id].sha256,
            "created_at": iso(d.created_at),
            "deleted_at": iso(d.deleted_at),
        }

    def ranking(self, r: Ranking) -> dict[str, Any]:
        demonstrations = self.local["demonstrations"]
        return {
            "polarity": r.polarity,
            "author": self.names[r.author_id],
            "created_at": iso(r.created_at),
            "tiers": [[demonstrations[i] for i in tier] for tier in r.tiers],
        }

    def run(self, r: Run) -> dict[str, Any]:
        return {
            "name": r.name,
            "phase": r.phase,
            "iteration": r.iteration,
            "progress": r.progress,
            "metrics": r.metrics,
            "checkpoint": r.checkpoint,
            "message": r.message,
            "answers_needed": r.answers_needed,
            "created_at": iso(r.created_at),
            "updated_at": iso(r.updated_at),
        }

    def manifest(self) -> dict[str, Any]:
        writers: dict[str, Callable[[Any], dict[str, Any]]] = {
            "trajectories": self.trajectory,
            "queries": self.query,
            "answers": self.answer,
            "demonstrations": self.demonstration,
            "rankings": self.ranking,
            "runs": self.run,
        }
        manifest: dict[str, Any] = {
            table: [write(row) for row in self.rows[table]] for table, write in writers.items()
        }
        people = {self.names[a.labeller_id] for a in self.rows["answers"]}
        people |= {self.names[d.uploader_id] for d in self.rows["demonstrations"]}
        people |= {self.names[r.author_id] for r in self.rows["rankings"]}
        return manifest | {
            "format": FORMAT,
            "env": convert.env(self.env).model_dump(mode="json", exclude={"id", "created_at"}),
            "env_created_at": iso(self.env.created_at),
            "labellers": [{"name": n, "role": self.roles[n]} for n in sorted(people)],
            "events": [
                {
                    "kind": e.kind,
                    "ref": self.local[EVENT_TABLES[e.kind]][e.ref_id],
                    "choice": e.choice,
                }
                for e in self.events
            ],
        }


def export_env(*, session: Session, env: Env) -> bytes:
    """One zip holding ``leopard-export.json`` and ``arrays/<sha256>.npz`` for every array."""
    exporter = _Exporter(session, env)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        text = json.dumps(exporter.manifest(), sort_keys=True, indent=1)
        archive.writestr(zipfile.ZipInfo(MANIFEST, date_time=ZIP_DATE), text)
        for blob in sorted(exporter.blobs.values(), key=lambda b: b.sha256):
            info = zipfile.ZipInfo(f"arrays/{blob.sha256}.npz", date_time=ZIP_DATE)
            archive.writestr(info, blob.data)
    return buffer.getvalue()
