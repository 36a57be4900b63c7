"""Trainer runs: status, progress and metrics history."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query

from server import crud
from server.deps import DB, AnyCaller, ReadSession, Training, errors
from server.schemas import ENV_NAME_PATTERN, NAME_PATTERN, RunPublic, RunUpdate

router = APIRouter(tags=["runs"])
RunName = Annotated[str, Path(pattern=NAME_PATTERN, max_length=200)]


@router.put("/runs/{name}", response_model=RunPublic, responses=errors(403, 404, 409))
async def put_run(name: RunName, body: RunUpdate, db: DB, _caller: Training) -> RunPublic:
    """Create or replace a run's state (its whole metrics history included)."""
    with db.transaction() as session:
        return crud.put_run(session=session, name=name, update=body)


@router.get("/runs/{name}", response_model=RunPublic, responses=errors(404))
async def get_run(name: RunName, session: ReadSession, _caller: AnyCaller) -> RunPublic:
    return crud.get_run(session=session, name=name)


@router.get("/runs", response_model=list[RunPublic], responses=errors(404))
async def list_runs(
    session: ReadSession,
    _caller: AnyCaller,
    env: Annotated[str | None, Query(pattern=ENV_NAME_PATTERN, max_length=200)] = None,
) -> list[RunPublic]:
    return crud.list_runs(session=session, env_name=env)
