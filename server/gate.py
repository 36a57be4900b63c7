"""The ASGI gate in front of the API: who is calling and how big the body may be, decided
before a single body byte is read.

A request without a valid token, or one declaring a body over its route's limit, is answered
401 or 413 at once (and the connection closed), so neither can make the server read, buffer or
spool anything. Bodies without a declared length (chunked) are counted as they arrive and cut
off with a 413 at the limit. The token is checked in the database on every request (through
`server.hotpath`, a single indexed lookup): a revoked or expired token fails on the very next
request, in every server process.

On PostgreSQL that lookup is a round trip of its own, as long as the lease or answer that
follows. So for those two calls, with a small declared body and a token this process has
already found valid, the gate leaves the check to the call itself: its one statement checks
the token first and refuses (401, nothing done) if it was revoked or has expired since
(`TokenChecker.deferred`). Any other request, or an unknown token, is checked here.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.errors import Unauthorized
from server.hotpath import SQL, HotPath
from server.models import utcnow
from server.tokens import Principal, hash_token

API_PREFIX = "/api/v1"
PUBLIC_PATHS = frozenset({API_PREFIX + "/health"})
PRINCIPAL = "principal"  # the request.state attribute the gate sets
DEFERRED_DIGEST = "token_digest"  # request.state: a token the call must check itself
MULTIPART_ALLOWANCE = 64 * 1024  # boundaries, part headers and the small form fields
# The calls that may check their token themselves (PostgreSQL), and their largest body then.
_SELF_CHECKING = re.compile(API_PREFIX + r"/queries/(lease|[0-9]+/answer)")
_SELF_CHECKED_BODY = 64 * 1024
_REMEMBERED = 100_000  # tokens remembered as once valid, per process
_LOOKUP = SQL(
    "SELECT l.id, l.name, l.role, t.revoked_at, t.expires_at, "
    "CASE WHEN t.revoked_at IS NOT NULL THEN 'revoked' "
    "WHEN t.expires_at IS NOT NULL AND t.expires_at <= :now THEN 'expired' ELSE 'ok' END "
    "FROM tokens t JOIN labellers l ON l.id = t.labeller_id WHERE t.token_hash = :digest"
)


@dataclass(frozen=True)
class BodyLimits:
    """The largest request body, in bytes, each kind of route accepts."""

    upload: int  # npz uploads: trajectories and demonstrations
    archive: int  # POST /import
    json: int  # everything else

    def for_request(self, method: str, path: str) -> int:
        if method == "POST" and path in (
            API_PREFIX + "/trajectories",
            API_PREFIX + "/demonstrations",
        ):
            return self.upload + MULTIPART_ALLOWANCE
        if method == "POST" and path == API_PREFIX + "/import":
            return self.archive + MULTIPART_ALLOWANCE
        return self.json


class Refusal(Exception):
    """Why a request is refused at the gate."""

    def __init__(self, status: int, detail: str) -> None:
        super().__init__(detail)
        self.status, self.detail = status, detail


class TokenChecker:
    """The caller of a token, looked up in the database (never decided by a cache)."""

    def __init__(self, hot: HotPath) -> None:
        self.hot = hot
        # Digests found valid in this process: only a hint that the call may check itself.
        self._valid_once: dict[str, Principal] = {}

    async def principal(self, digest: str) -> Principal:
        """Raises: Refusal: 401, unknown, revoked or expired token."""
        now = self.hot.stamp(utcnow())
        row = await self.hot.lookup(_LOOKUP, {"digest": digest, "now": now})
        if row is None or row[5] != "ok":
            self._valid_once.pop(digest, None)
        if row is None:
            raise Refusal(401, "invalid token")
        if row[5] != "ok":
            when = self.hot.parse_time(row[3] if row[5] == "revoked" else row[4])
            stamp = when.isoformat() if when is not None else "an unknown time"
            raise Refusal(401, f"token {row[5]} at {stamp}; ask an admin for a new one")
        principal = Principal(id=row[0], name=row[1], role=row[2])
        if len(self._valid_once) >= _REMEMBERED:
            self._valid_once.clear()
        self._valid_once[digest] = principal
        return principal

    def deferred(
        self, method: str, path: str, length: bytes | None, digest: str
    ) -> Principal | None:
        """The principal, if this request's own statement may check its token instead."""
        if self.hot.dialect != "postgresql" or method != "POST":
            return None
        if length is None or not length.isdigit() or int(length) > _SELF_CHECKED_BODY:
            return None  # the body is read before the check: only a small, declared one
        if not _SELF_CHECKING.fullmatch(path):
            return None
        return self._valid_once.get(digest)

    async def refusal(self, digest: str) -> Exception:
        """The 401 for a token its call found no longer valid, worded as the gate words it."""
        try:
            await self.principal(digest)
        except Refusal as refusal:
            return Unauthorized(refusal.detail)
        return Unauthorized("the token was refused; send the request again")


class Gate:
    """ASGI middleware: authenticate, then pass on with a receive that enforces the limit."""

    def __init__(self, app: ASGIApp, *, tokens: TokenChecker, limits: BodyLimits) -> None:
        self.app = app
        self.tokens = tokens
        self.limits = limits

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path, method = scope["path"], scope["method"]
        limit = self.limits.for_request(method, path)
        headers = dict(scope["headers"])
        try:
            _check_declared_length(headers.get(b"content-length"), limit)
            if path.startswith(API_PREFIX + "/") and path not in PUBLIC_PATHS:
                digest = _digest(headers.get(b"authorization", b""))
                state = scope.setdefault("state", {})
                length = headers.get(b"content-length")
                principal = self.tokens.deferred(method, path, length, digest)
                if principal is not None:
                    state[DEFERRED_DIGEST] = digest
                else:
                    principal = await self.tokens.principal(digest)
                state[PRINCIPAL] = principal
        except Refusal as refusal:
            await _refuse(send, refusal)
            return
        await self.app(scope, _limited(receive, limit), send)


def _digest(header: bytes) -> str:
    scheme, _, token = header.decode("latin-1").partition(" ")
    token = token.strip()
    if scheme.lower() != "bearer" or not token:
        raise Refusal(401, "missing bearer token: send 'Authorization: Bearer <token>'")
    return hash_token(token)


def _check_declared_length(value: bytes | None, limit: int) -> None:
    if value is not None and value.isdigit() and int(value) > limit:
        raise Refusal(
            413, f"request too large: a body of {int(value)} bytes, the limit here is {limit}"
        )


def _limited(receive: Receive, limit: int) -> Receive:
    received = 0

    async def limited_receive() -> Message:
        nonlocal received
        message = await receive()
        if message["type"] == "http.request":
            received += len(message.get("body", b""))
            if received > limit:
                raise HTTPException(413, f"request too large: the limit here is {limit} bytes")
        return message

    return limited_receive


async def _refuse(send: Send, refusal: Refusal) -> None:
    body = json.dumps({"detail": refusal.detail}).encode()
    headers = [
        (b"content-type", b"application/json"),
        (b"content-length", str(len(body)).encode()),
        # The body was not read: close, rather than read and discard what the client sends.
        (b"connection", b"close"),
    ]
    if refusal.status == 401:
        headers.append((b"www-authenticate", b"Bearer"))
    await send({"type": "http.response.start", "status": refusal.status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
