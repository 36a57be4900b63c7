"""Queries: created and read by the trainer (labellers lease them: `routers.labelling`)."""

from __future__ import annotations

from fastapi import APIRouter, Response

from server import queue
from server.deps import DB, AnyCaller, AppSettings, IdPath, ReadSession, Training, errors
from server.schemas import QueryCreate, QueryPublic

router = APIRouter(tags=["queries"])


@router.post(
    "/queries", response_model=QueryPublic, status_code=201, responses=errors(403, 404, 409)
)
async def create_query(
    body: QueryCreate, db: DB, settings: AppSettings, _caller: Training, response: Response
) -> QueryPublic:
    """Ask for a comparison of two fragments (201); a repeated idempotency key gives 200."""
    with db.transaction() as session:
        query, created = queue.create_query(
            session=session, body=body, default_answers=settings.answers_per_query
        )
    response.status_code = 201 if created else 200
    return query


@router.get("/queries/{query_id}", response_model=QueryPublic, responses=errors(404))
async def get_query(query_id: IdPath, session: ReadSession, _caller: AnyCaller) -> QueryPublic:
    return queue.get_query(session=session, query_id=query_id)
