"""Request dependencies: database sessions and bearer-token authentication."""

from __future__ import annotations

import time
from collections.abc import AsyncIterator, Callable, Coroutine
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Path, Request
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.config import Settings
from server.db import Database
from server.errors import Forbidden, Unauthorized
from server.hotpath import HotConnection
from server.models import Labeller, Token
from server.schemas import MAX_INT, ErrorResponse
from server.tokens import ROLE_GRANTS, hash_token


@dataclass(frozen=True)
class Principal:
    """Who is calling: the labeller row a token belongs to."""

    id: int
    name: str
    role: str


# Every dependency and route is async: the database work of a request is short and runs on
# the event loop, so one server process never contends with itself for the SQLite write lock
# and no request pays a thread-pool hop. Writers use `Database.transaction()` and must not
# await inside it; CPU-heavy work (npz validation) goes to the thread pool outside it.


async def database(request: Request) -> Database:
    return request.app.state.database


async def hot_connection(request: Request) -> HotConnection:
    return request.app.state.hot


async def settings(request: Request) -> Settings:
    return request.app.state.settings


async def get_reader(request: Request) -> AsyncIterator[Session]:
    """A read-only session, closed after the response."""
    session = request.app.state.database.reader()
    try:
        yield session
    finally:
        session.close()


IdPath = Annotated[int, Path(ge=1, le=MAX_INT)]
ReadSession = Annotated[Session, Depends(get_reader)]
DB = Annotated[Database, Depends(database)]
Hot = Annotated[HotConnection, Depends(hot_connection)]
AppSettings = Annotated[Settings, Depends(settings)]


class TokenCache:
    """Recently verified token digests, so most requests skip the token lookup."""

    def __init__(self, ttl: float) -> None:
        self.ttl = ttl
        self._entries: dict[str, tuple[Principal, float]] = {}

    def get(self, digest: str) -> Principal | None:
        entry = self._entries.get(digest)
        if entry is None or entry[1] < time.monotonic():
            return None
        return entry[0]

    def put(self, digest: str, principal: Principal) -> None:
        if len(self._entries) > 10_000:
            self._entries.clear()
        self._entries[digest] = (principal, time.monotonic() + self.ttl)


def _lookup(db: Database, digest: str) -> Principal | None:
    with db.reader() as session:
        row = session.execute(
            select(Labeller.id, Labeller.name, Labeller.role)
            .join(Token, Token.labeller_id == Labeller.id)
            .where(Token.token_hash == digest)
        ).first()
    return None if row is None else Principal(id=row[0], name=row[1], role=row[2])


async def current_principal(request: Request) -> Principal:
    """The caller named by the ``Authorization: Bearer`` header. Raises 401 otherwise."""
    header = request.headers.get("authorization", "")
    scheme, _, token = header.partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        raise Unauthorized("missing bearer token: send 'Authorization: Bearer <token>'")
    digest = hash_token(token.strip())
    cache: TokenCache = request.app.state.token_cache
    principal = cache.get(digest)
    if principal is None:
        principal = _lookup(request.app.state.database, digest)
        if principal is None:
            raise Unauthorized("invalid token")
        cache.put(digest, principal)
    return principal


def require(*roles: str) -> Callable[[Request], Coroutine[Any, Any, Principal]]:
    """A dependency admitting callers whose role grants one of ``roles`` (403 otherwise)."""

    async def dependency(request: Request) -> Principal:
        principal = await current_principal(request)
        if not ROLE_GRANTS[principal.role] & set(roles):
            wanted = " or ".join(roles)
            raise Forbidden(f"this call needs the {wanted} role; your token is a {principal.role}")
        return principal

    return dependency


AnyCaller = Annotated[Principal, Depends(current_principal)]
Labelling = Annotated[Principal, Depends(require("labeller"))]
Training = Annotated[Principal, Depends(require("trainer"))]
Admin = Annotated[Principal, Depends(require("admin"))]


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` documenting the error statuses a route may return."""
    described = {
        400: "bad request",
        401: "missing or invalid token",
        403: "the token's role may not make this call",
        404: "not found",
        409: "conflicts with what is stored",
        413: "file too large",
        422: "invalid input; detail names the field or array",
    }
    return {
        code: {"model": ErrorResponse, "description": described[code]}
        for code in (401, 422, *codes)
    }
