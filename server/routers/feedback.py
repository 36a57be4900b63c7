"""The trainer's feed: everything new since a cursor, in order, in pages."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from server import crud
from server.deps import AppSettings, ReadSession, Training, errors
from server.errors import Unprocessable
from server.feed import feedback_page
from server.schemas import ENV_NAME_PATTERN, MAX_INT, FeedbackPage

router = APIRouter(tags=["feedback"])


@router.get("/feedback", response_model=FeedbackPage, responses=errors(403, 404))
async def feedback(
    session: ReadSession,
    settings: AppSettings,
    _caller: Training,
    env: Annotated[str, Query(pattern=ENV_NAME_PATTERN, max_length=200)],
    after: Annotated[int, Query(ge=0, le=MAX_INT, description="the previous next_cursor")] = 0,
    limit: Annotated[int, Query(ge=1, le=MAX_INT)] = 500,
) -> FeedbackPage:
    """Preferences, demonstrations (added and deleted) and rankings with cursor > ``after``."""
    if limit > settings.max_feedback_page:
        raise Unprocessable(f"limit: at most {settings.max_feedback_page} items per page")
    env_row = crud.get_env_row(session=session, name=env)
    return feedback_page(session=session, env=env_row, after=after, limit=limit)
