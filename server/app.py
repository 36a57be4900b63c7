"""The FastAPI application factory."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError, IntegrityError
from starlette.exceptions import HTTPException as StarletteHTTPException

from leopard import __version__
from server.checkpoint import WalCheckpointer
from server.config import Settings
from server.db import Database, is_sqlite_file
from server.deps import TokenCache
from server.errors import APIError
from server.hotpath import HotConnection
from server.migrate import require_current_schema
from server.routers import (
    admin,
    demonstrations,
    envs,
    feedback,
    health,
    labelling,
    queries,
    runs,
    trajectories,
)

API_PREFIX = "/api/v1"
# Matching walks the routers in order: the labelling routes, called most, come first.
ROUTERS = (labelling, queries, health, envs, trajectories, demonstrations, feedback, runs, admin)


def _describe(error: dict[str, Any]) -> str:
    location = ".".join(str(part) for part in error.get("loc", ()))
    return f"{location}: {error.get('msg', 'invalid')}" if location else str(error.get("msg"))


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(APIError)
    async def _api_error(_request: Request, error: APIError) -> JSONResponse:
        return JSONResponse({"detail": error.detail}, status_code=error.status_code)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, error: RequestValidationError) -> JSONResponse:
        detail = "; ".join(_describe(item) for item in error.errors()[:5])
        return JSONResponse({"detail": detail or "invalid request"}, status_code=422)

    @app.exception_handler(UnicodeEncodeError)
    async def _unencodable(_request: Request, _error: UnicodeEncodeError) -> JSONResponse:
        # Lone UTF-16 surrogates pass JSON decoding but cannot be stored as text.
        detail = "text fields must be valid Unicode (no lone surrogate code points)"
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(DataError)
    async def _unstorable(_request: Request, error: DataError) -> JSONResponse:
        # e.g. a NUL character, which PostgreSQL text cannot hold.
        reason = str(error.orig).splitlines()[0] if error.orig else "invalid value"
        return JSONResponse({"detail": f"a value cannot be stored: {reason}"}, status_code=422)

    @app.exception_handler(IntegrityError)
    async def _raced(_request: Request, _error: IntegrityError) -> JSONResponse:
        # Checks run before writes; this is a concurrent request that stored the same key.
        detail = "conflicts with a row stored at the same moment; retry the request"
        return JSONResponse({"detail": detail}, status_code=409)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request: Request, error: StarletteHTTPException) -> JSONResponse:
        return JSONResponse(
            {"detail": str(error.detail)}, status_code=error.status_code, headers=error.headers
        )


def create_app(settings: Settings | None = None, *, check_schema: bool = True) -> FastAPI:
    """Build the app for ``settings`` (default: from the environment).

    Raises:
        SchemaError: ``check_schema`` and the database is not at the migrations' head.
    """
    settings = settings or Settings()
    checkpoints = settings.sqlite_checkpoint_seconds > 0 and is_sqlite_file(settings.db_url)
    database = Database(
        settings.db_url,
        busy_timeout_ms=settings.sqlite_busy_timeout_ms,
        autocheckpoint=not checkpoints,
    )
    if check_schema:
        require_current_schema(database.engine)

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        checkpointer = None
        if checkpoints:
            interval = settings.sqlite_checkpoint_seconds
            checkpointer = WalCheckpointer(settings.db_url, interval=interval)
            checkpointer.start()
        yield
        if checkpointer is not None:
            checkpointer.stop()
        hot.close()
        database.dispose()

    app = FastAPI(
        title="LEOPARD feedback server",
        version=__version__,
        description="Preferences, demonstrations and rankings for LEOPARD reward learning.",
        lifespan=lifespan,
        # Backstop for bodies without a Content-Length; routes check the real limits.
        max_body_size=16 * settings.max_upload_bytes + 1024 * 1024,
    )
    app.state.settings = settings
    app.state.database = database
    app.state.hot = hot = HotConnection(database.engine)
    app.state.token_cache = TokenCache(settings.auth_cache_seconds)
    _install_error_handlers(app)
    for module in ROUTERS:
        app.include_router(module.router, prefix=API_PREFIX)
    return app
