"""Agent trajectories: npz upload by the trainer, metadata and arrays for everyone."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, Request, Response, UploadFile

from server import crud
from server.deps import DB, AnyCaller, AppSettings, IdPath, ReadSession, Training, errors
from server.schemas import ENV_NAME_PATTERN, MAX_INT, TrajectoryPublic
from server.uploads import refuse_oversize_body, validated_upload

router = APIRouter(tags=["trajectories"])
NPZ = "application/octet-stream"


@router.post(
    "/trajectories",
    response_model=TrajectoryPublic,
    status_code=201,
    responses=errors(403, 404, 409, 413),
)
async def upload_trajectory(
    request: Request,
    response: Response,
    db: DB,
    settings: AppSettings,
    _caller: Training,
    file: Annotated[UploadFile, File(description="npz archive (see server.arrays)")],
    env: Annotated[str, Form(pattern=ENV_NAME_PATTERN, max_length=200)],
    run: Annotated[str | None, Form(max_length=200)] = None,
    iteration: Annotated[int | None, Form(ge=0, le=MAX_INT)] = None,
    policy_checkpoint: Annotated[str | None, Form(max_length=4096)] = None,
    idempotency_key: Annotated[str | None, Form(min_length=1, max_length=200)] = None,
) -> TrajectoryPublic:
    """Store a validated trajectory (201); a repeated idempotency key returns it with 200."""
    refuse_oversize_body(request, settings.max_upload_bytes)
    canonical, length = await validated_upload(db, env, file, settings.max_upload_bytes)
    with db.transaction() as session:
        trajectory, created = crud.create_trajectory(
            session=session,
            env_name=env,
            canonical=canonical,
            length=length,
            run=run,
            iteration=iteration,
            policy_checkpoint=policy_checkpoint,
            idempotency_key=idempotency_key,
        )
    response.status_code = 201 if created else 200
    return trajectory


@router.get("/trajectories/{trajectory_id}", response_model=TrajectoryPublic, responses=errors(404))
async def get_trajectory(
    trajectory_id: IdPath, session: ReadSession, _caller: AnyCaller
) -> TrajectoryPublic:
    return crud.get_trajectory(session=session, trajectory_id=trajectory_id)


@router.get(
    "/trajectories/{trajectory_id}/arrays",
    response_class=Response,
    responses=errors(404) | {200: {"content": {NPZ: {}}, "description": "the npz archive"}},
)
async def get_trajectory_arrays(
    trajectory_id: IdPath, session: ReadSession, _caller: AnyCaller
) -> Response:
    data = crud.trajectory_arrays(session=session, trajectory_id=trajectory_id)
    return Response(content=data, media_type=NPZ)
