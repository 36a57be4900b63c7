"""Agent trajectories: npz upload by the trainer, metadata and arrays for everyone."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Response, UploadFile
from pydantic import AfterValidator

from server import crud
from server.deps import (
    DB,
    AnyCaller,
    AppSettings,
    IdPath,
    Training,
    absent_not_null,
    errors,
    repeated,
)
from server.schemas import ENV_NAME_PATTERN, MAX_INT, NAME_PATTERN, TrajectoryPublic, no_nul
from server.schemas.common import TEXT_SCHEMA
from server.uploads import validated_upload

router = APIRouter(tags=["trajectories"])
NPZ = "application/octet-stream"


@router.post(
    "/trajectories",
    response_model=TrajectoryPublic,
    status_code=201,
    responses=errors(403, 404, 409, body=True) | repeated(TrajectoryPublic),
)
async def upload_trajectory(
    response: Response,
    db: DB,
    settings: AppSettings,
    _caller: Training,
    file: Annotated[UploadFile, File(description="npz archive (see server.arrays)")],
    env: Annotated[str, Form(pattern=ENV_NAME_PATTERN, max_length=200)],
    run: Annotated[str | None, Form(pattern=NAME_PATTERN, max_length=200)] = None,
    iteration: Annotated[
        int | None, Form(ge=0, le=MAX_INT, json_schema_extra=absent_not_null)
    ] = None,
    policy_checkpoint: Annotated[
        str | None, Form(max_length=4096, json_schema_extra=TEXT_SCHEMA), AfterValidator(no_nul)
    ] = None,
    idempotency_key: Annotated[
        str | None,
        Form(min_length=1, max_length=200, json_schema_extra=TEXT_SCHEMA),
        AfterValidator(no_nul),
    ] = None,
) -> TrajectoryPublic:
    """Store a validated trajectory (201); a repeated idempotency key returns it with 200."""
    arrays = await validated_upload(db, env, file, settings)
    trajectory, created = await db.write(
        crud.create_trajectory,
        env_name=env,
        canonical=arrays.canonical,
        length=arrays.length,
        run=run,
        iteration=iteration,
        policy_checkpoint=policy_checkpoint,
        idempotency_key=idempotency_key,
    )
    response.status_code = 201 if created else 200
    return trajectory


@router.get(
    "/trajectories/{trajectory_id:int}", response_model=TrajectoryPublic, responses=errors(404)
)
async def get_trajectory(trajectory_id: IdPath, db: DB, _caller: AnyCaller) -> TrajectoryPublic:
    return await db.read(crud.get_trajectory, trajectory_id=trajectory_id)


@router.get(
    "/trajectories/{trajectory_id:int}/arrays",
    response_class=Response,
    responses=errors(404) | {200: {"content": {NPZ: {}}, "description": "the npz archive"}},
)
async def get_trajectory_arrays(trajectory_id: IdPath, db: DB, _caller: AnyCaller) -> Response:
    data = await db.read(crud.trajectory_arrays, trajectory_id=trajectory_id)
    return Response(content=data, media_type=NPZ)
