"""Demonstrations: npz upload with a polarity and a note, listing, arrays, deletion."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Query, Request, Response, UploadFile

from server import crud
from server.deps import DB, AnyCaller, AppSettings, IdPath, Labelling, ReadSession, errors
from server.schemas import ENV_NAME_PATTERN, DemonstrationPublic, Polarity
from server.uploads import refuse_oversize_body, validated_upload

router = APIRouter(tags=["demonstrations"])
NPZ = "application/octet-stream"


@router.post(
    "/demonstrations",
    response_model=DemonstrationPublic,
    status_code=201,
    responses=errors(403, 404, 413),
)
async def upload_demonstration(
    request: Request,
    db: DB,
    settings: AppSettings,
    caller: Labelling,
    file: Annotated[UploadFile, File(description="npz archive (see server.arrays)")],
    env: Annotated[str, Form(pattern=ENV_NAME_PATTERN, max_length=200)],
    polarity: Annotated[Polarity, Form()],
    note: Annotated[str, Form(max_length=10_000)] = "",
) -> DemonstrationPublic:
    """Store a validated demonstration and announce it on the feedback feed."""
    refuse_oversize_body(request, settings.max_upload_bytes)
    canonical, length = await validated_upload(db, env, file, settings.max_upload_bytes)
    with db.transaction() as session:
        return crud.create_demonstration(
            session=session,
            env_name=env,
            polarity=polarity,
            canonical=canonical,
            length=length,
            uploader_id=caller.id,
            note=note,
        )


@router.get("/demonstrations", response_model=list[DemonstrationPublic], responses=errors(404))
async def list_demonstrations(
    session: ReadSession,
    _caller: AnyCaller,
    env: Annotated[str, Query(pattern=ENV_NAME_PATTERN, max_length=200)],
    polarity: Polarity | None = None,
) -> list[DemonstrationPublic]:
    """The env's demonstrations that are not deleted, oldest first."""
    return crud.list_demonstrations(session=session, env_name=env, polarity=polarity)


@router.get(
    "/demonstrations/{demonstration_id}",
    response_model=DemonstrationPublic,
    responses=errors(404),
)
async def get_demonstration(
    demonstration_id: IdPath, session: ReadSession, _caller: AnyCaller
) -> DemonstrationPublic:
    return crud.get_demonstration(session=session, demonstration_id=demonstration_id)


@router.get(
    "/demonstrations/{demonstration_id}/arrays",
    response_class=Response,
    responses=errors(404) | {200: {"content": {NPZ: {}}, "description": "the npz archive"}},
)
async def get_demonstration_arrays(
    demonstration_id: IdPath, session: ReadSession, _caller: AnyCaller
) -> Response:
    data = crud.demonstration_arrays(session=session, demonstration_id=demonstration_id)
    return Response(content=data, media_type=NPZ)


@router.delete("/demonstrations/{demonstration_id}", status_code=204, responses=errors(403, 404))
async def delete_demonstration(demonstration_id: IdPath, db: DB, caller: Labelling) -> None:
    """Delete a demonstration; a current ranking holding it is superseded without it."""
    with db.transaction() as session:
        crud.delete_demonstration(
            session=session, demonstration_id=demonstration_id, actor_id=caller.id
        )
