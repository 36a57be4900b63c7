"""Request dependencies: the database, settings, the caller (set by `server.gate`) and roles.

Every dependency and route is async. Database work goes through `Database.read`/`write` (on
the event loop for SQLite, in threads for PostgreSQL) or `server.hotpath`; CPU-heavy work (npz
validation) goes to the thread pool.
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from typing import Annotated, Any

from fastapi import Depends, Path, Request
from starlette.convertors import Convertor, register_url_convertor

from server.config import Settings
from server.db import Database
from server.errors import Forbidden, Unauthorized
from server.gate import PRINCIPAL
from server.schemas import ENV_NAME_PATTERN, ENV_NAME_REGEX, MAX_INT, NAME_PATTERN, ErrorResponse
from server.tokens import ROLE_GRANTS, Principal

__all__ = ["Principal"]


async def database(request: Request) -> Database:
    return request.app.state.database


async def settings(request: Request) -> Settings:
    return request.app.state.settings


class EnvNameConvertor(Convertor[str]):
    """``{env:envname}`` in a route path: one optional slash, no "." or ".." segment, so
    ``/envs/{env}`` never swallows ``/envs/{env}/rankings/{polarity}``."""

    regex = ENV_NAME_REGEX

    def convert(self, value: str) -> str:
        return value

    def to_string(self, value: str) -> str:
        return value


register_url_convertor("envname", EnvNameConvertor())

IdPath = Annotated[int, Path(ge=1, le=MAX_INT)]
EnvPath = Annotated[str, Path(pattern=ENV_NAME_PATTERN, max_length=200)]
RunPath = Annotated[str, Path(pattern=NAME_PATTERN, max_length=200)]
DB = Annotated[Database, Depends(database)]
AppSettings = Annotated[Settings, Depends(settings)]


async def current_principal(request: Request) -> Principal:
    """The caller, as authenticated by `server.gate` before the body was read."""
    principal = getattr(request.state, PRINCIPAL, None)
    if principal is None:
        raise Unauthorized("missing bearer token: send 'Authorization: Bearer <token>'")
    return principal


def authorize(request: Request, *roles: str) -> Principal:
    """The caller, if their role grants one of ``roles`` (403 otherwise). Called directly by
    the labelling routes, which save FastAPI's dependency solving; `require` for the rest."""
    principal = getattr(request.state, PRINCIPAL, None)
    if principal is None:
        raise Unauthorized("missing bearer token: send 'Authorization: Bearer <token>'")
    if not ROLE_GRANTS[principal.role] & set(roles):
        wanted = " or ".join(roles)
        raise Forbidden(f"this call needs the {wanted} role; your token is a {principal.role}")
    return principal


def require(*roles: str) -> Callable[[Request], Coroutine[Any, Any, Principal]]:
    """A dependency admitting callers whose role grants one of ``roles`` (403 otherwise)."""

    async def dependency(request: Request) -> Principal:
        return authorize(request, *roles)

    return dependency


AnyCaller = Annotated[Principal, Depends(current_principal)]
Labelling = Annotated[Principal, Depends(require("labeller"))]
Training = Annotated[Principal, Depends(require("trainer"))]
Admin = Annotated[Principal, Depends(require("admin"))]

_DESCRIBED = {
    200: "the same request was made before: the stored result, nothing new stored",
    400: "the body could not be decoded (not JSON, not multipart)",
    401: "missing, invalid, expired or revoked token",
    403: "the token's role (or ownership) does not allow this call",
    404: "not found",
    409: "conflicts with what is stored",
    413: "request or file too large",
    422: "invalid input; detail names the field or array",
}


def absent_not_null(schema: dict[str, Any]) -> None:
    """``json_schema_extra`` for an optional form field: a form cannot send null, only leave
    the field out, so its schema is the non-null branch alone."""
    branches = [branch for branch in schema.pop("anyOf", []) if branch.get("type") != "null"]
    if len(branches) == 1:
        schema.update(branches[0])


def errors(*codes: int, body: bool = False) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` documenting the error statuses a route may return (and 400 for
    an undecodable body when it takes one). Every route may answer 401, 413 and 422."""
    listed = (401, 413, 422, *((400,) if body else ()), *codes)
    return {code: {"model": ErrorResponse, "description": _DESCRIBED[code]} for code in listed}


def repeated(model: Any) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entry for an idempotent repeat answered 200."""
    return {200: {"model": model, "description": _DESCRIBED[200]}}
