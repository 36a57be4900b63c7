"""The FastAPI application factory."""

from __future__ import annotations

import re
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.routing import APIRoute
from sqlalchemy.exc import DataError, IntegrityError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import compile_path

from leopard import __version__
from server.checkpoint import WalCheckpointer
from server.config import Settings
from server.db import Database, is_sqlite_file
from server.errors import APIError
from server.gate import API_PREFIX, PUBLIC_PATHS, BodyLimits, Gate, TokenChecker
from server.hotpath import HotPath
from server.migrate import require_current_schema
from server.routers import (
    admin,
    answers,
    demonstrations,
    envs,
    feedback,
    health,
    labelling,
    queries,
    runs,
    tokens,
    trajectories,
)

# Matching walks the routers in order: the labelling routes, called most, come first.
ROUTERS = (
    labelling,
    queries,
    answers,
    health,
    envs,
    trajectories,
    demonstrations,
    feedback,
    runs,
    tokens,
    admin,
)


def _describe(error: dict[str, Any]) -> str:
    location = ".".join(str(part) for part in error.get("loc", ()))
    return f"{location}: {error.get('msg', 'invalid')}" if location else str(error.get("msg"))


MethodTable = list[tuple[re.Pattern[str], frozenset[str]]]


def _method_table() -> MethodTable:
    """Each API route's path pattern and methods, for the ``Allow`` header of a 405 (built
    from the routers themselves: the app's own route list nests included routers)."""
    table: MethodTable = []
    for module in ROUTERS:
        for route in module.router.routes:
            if isinstance(route, APIRoute):
                pattern, _format, _convertors = compile_path(API_PREFIX + route.path)
                table.append((pattern, frozenset(route.methods or ())))
    return table


def _allowed_methods(request: Request) -> str:
    """Every method some route serves at this path (a 405 must list them all)."""
    path = request.scope["path"]
    methods: set[str] = set()
    for pattern, served in request.app.state.method_table:
        if pattern.match(path):
            methods |= served
    return ", ".join(sorted(methods))


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(APIError)
    async def _api_error(_request: Request, error: APIError) -> JSONResponse:
        return JSONResponse({"detail": error.detail}, status_code=error.status_code)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, error: RequestValidationError) -> JSONResponse:
        problems = list(error.errors())
        undecodable = [item for item in problems if item.get("type") == "json_invalid"]
        if undecodable:
            reason = (undecodable[0].get("ctx") or {}).get("error") or undecodable[0].get("msg")
            return JSONResponse({"detail": f"the body is not valid JSON ({reason})"}, 400)
        detail = "; ".join(_describe(item) for item in problems[:5])
        return JSONResponse({"detail": detail or "invalid request"}, status_code=422)

    @app.exception_handler(UnicodeEncodeError)
    async def _unencodable(_request: Request, _error: UnicodeEncodeError) -> JSONResponse:
        # Lone UTF-16 surrogates pass JSON decoding but cannot be stored as text.
        detail = "text fields must be valid Unicode (no lone surrogate code points)"
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(DataError)
    async def _unstorable(_request: Request, error: DataError) -> JSONResponse:
        reason = str(error.orig).splitlines()[0] if error.orig else "invalid value"
        return JSONResponse({"detail": f"a value cannot be stored: {reason}"}, status_code=422)

    @app.exception_handler(IntegrityError)
    async def _raced(_request: Request, _error: IntegrityError) -> JSONResponse:
        # Checks run before writes; this is a concurrent request that stored the same key.
        detail = "conflicts with a row stored at the same moment; retry the request"
        return JSONResponse({"detail": detail}, status_code=409)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, error: StarletteHTTPException) -> JSONResponse:
        headers = dict(error.headers or {})
        detail = str(error.detail)
        if error.status_code == 405:
            headers["Allow"] = _allowed_methods(request)
            detail = f"{request.method} is not allowed here; allowed: {headers['Allow']}"
        elif error.status_code == 404 and detail == "Not Found":  # no route matched
            detail = (
                f"no API endpoint at {request.url.path} (names never hold '.' or '..' "
                "segments; see /docs)"
            )
        return JSONResponse({"detail": detail}, status_code=error.status_code, headers=headers)


def _declare_bearer_auth(app: FastAPI) -> None:
    """Every operation but the public ones takes ``Authorization: Bearer <token>``."""
    generate: Callable[[], dict[str, Any]] = app.openapi

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            schema = generate()
            components = schema.setdefault("components", {})
            components["securitySchemes"] = {"bearer": {"type": "http", "scheme": "bearer"}}
            for path, operations in schema["paths"].items():
                if path not in PUBLIC_PATHS:
                    for operation in operations.values():
                        operation["security"] = [{"bearer": []}]
        return app.openapi_schema or {}

    app.openapi = openapi  # type: ignore[method-assign]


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
        threads=settings.db_connections,
    )
    if check_schema:
        require_current_schema(database.engine)
    hot = HotPath(database.engine, pool_size=settings.db_connections)

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        checkpointer = None
        if checkpoints:
            checkpointer = WalCheckpointer(
                settings.db_url, interval=settings.sqlite_checkpoint_seconds
            )
            checkpointer.start()
        yield
        if checkpointer is not None:
            checkpointer.stop()
        await hot.close()
        database.dispose()

    app = FastAPI(
        title="LEOPARD feedback server",
        version=__version__,
        description="Preferences, demonstrations and rankings for LEOPARD reward learning.",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.database = database
    app.state.hot = hot
    app.state.tokens = TokenChecker(hot)
    app.state.method_table = _method_table()
    _install_error_handlers(app)
    for module in ROUTERS:
        app.include_router(module.router, prefix=API_PREFIX)
    _declare_bearer_auth(app)
    limits = BodyLimits(
        upload=settings.max_upload_bytes,
        archive=settings.max_archive_bytes,
        json=settings.max_json_bytes,
    )
    app.add_middleware(labelling.FastLane)  # inside the gate: it needs the caller
    app.add_middleware(Gate, tokens=app.state.tokens, limits=limits)
    return app


def app_from_environment() -> FastAPI:
    """`create_app` with settings from ``LEOPARD_*`` variables (for uvicorn's workers)."""
    return create_app()
