"""Labeller statistics and whole-env export/import."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Query, Request, Response, UploadFile

from server import crud
from server.deps import DB, Admin, AnyCaller, AppSettings, ReadSession, errors
from server.export import export_env
from server.importer import import_archive
from server.schemas import ENV_NAME_PATTERN, ImportResult, LabellerStatsPublic
from server.stats import labeller_stats
from server.uploads import read_upload, refuse_oversize_body

router = APIRouter(tags=["admin"])
EnvName = Annotated[str, Query(pattern=ENV_NAME_PATTERN, max_length=200)]
ZIP = "application/zip"


@router.get("/stats/labellers", response_model=LabellerStatsPublic, responses=errors(404))
async def get_labeller_stats(
    env: EnvName, session: ReadSession, _caller: AnyCaller
) -> LabellerStatsPublic:
    """Answers, median seconds per answer and agreement on shared queries, per labeller."""
    return labeller_stats(session=session, env=crud.get_env_row(session=session, name=env))


@router.get(
    "/export",
    response_class=Response,
    responses=errors(403, 404) | {200: {"content": {ZIP: {}}, "description": "the archive"}},
)
async def export(env: EnvName, session: ReadSession, _caller: Admin) -> Response:
    """Everything one env holds as one zip (JSON manifest + npz arrays)."""
    data = export_env(session=session, env=crud.get_env_row(session=session, name=env))
    safe = env.replace("/", "_")
    headers = {"Content-Disposition": f'attachment; filename="{safe}.zip"'}
    return Response(content=data, media_type=ZIP, headers=headers)


@router.post(
    "/import",
    response_model=ImportResult,
    status_code=201,
    responses=errors(403, 409, 413),
)
async def import_(
    request: Request,
    db: DB,
    settings: AppSettings,
    _caller: Admin,
    file: Annotated[UploadFile, File(description="a zip written by GET /export")],
) -> ImportResult:
    """Recreate an exported env with all its feedback (409 if the env exists here)."""
    limit = 16 * settings.max_upload_bytes
    refuse_oversize_body(request, limit)
    data = await read_upload(file, limit)
    with db.transaction() as session:
        return import_archive(session=session, data=data)
