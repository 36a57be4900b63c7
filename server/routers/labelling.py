"""Leasing and answering queries: the two calls labellers make all day.

They are the server's hot path, so they skip what costs FastAPI more than the database work
(per call ~0.2 ms of dependency solving, body decoding and response-model passes): the body is
parsed by pydantic straight from the raw bytes, app state and the caller's role are read
directly, and the reply is serialised once. The OpenAPI document still describes both bodies
and replies.

`FastLane` goes further: it hands the plain form of both calls to these same functions before
FastAPI's router sees them, which saves the route matching, the path parameter's validation
and the exception middleware, most of what an answer cost the server besides its SQL. Anything
else (another method, a query id out of range) takes FastAPI's way, so its answer is the same.
"""

from __future__ import annotations

import inspect
import re
import time
from typing import Any, TypeVar

from fastapi import APIRouter, Request, Response
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel, ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Receive, Scope, Send

from server import leases
from server.deps import IdPath, authorize, errors
from server.gate import API_PREFIX, DEFERRED_DIGEST
from server.schemas import MAX_INT, AnswerCreate, AnswerPublic, LeaseRequest, QueryLease

router = APIRouter(tags=["labelling"])
JSON = "application/json"
ModelT = TypeVar("ModelT", bound=BaseModel)


def _body_schema(model: type[BaseModel]) -> dict[str, Any]:
    schema = {"schema": model.model_json_schema()}
    return {"requestBody": {"required": True, "content": {JSON: schema}}}


async def parse_body(request: Request, model: type[ModelT]) -> ModelT:
    """``model`` validated straight from the raw body (a 400 if it is not JSON at all)."""
    try:
        return model.model_validate_json(await request.body())
    except ValidationError as error:
        details = error.errors(include_url=False)
        raise RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in details]) from None


def _json(model: BaseModel, status_code: int = 200) -> Response:
    return Response(model.model_dump_json(), status_code=status_code, media_type=JSON)


@router.post(
    "/queries/lease",
    response_model=QueryLease,
    responses=errors(403, 404, body=True) | {204: {"description": "nothing to label right now"}},
    openapi_extra=_body_schema(LeaseRequest),
)
async def lease_query(request: Request) -> Response:
    """Lease the highest-priority query you have not answered (or renew the one you hold),
    optionally only of one env or run."""
    caller = authorize(request, "labeller")
    body = await parse_body(request, LeaseRequest)
    seconds = body.seconds if body.seconds is not None else request.app.state.settings.lease_seconds
    digest = getattr(request.state, DEFERRED_DIGEST, None)
    try:
        async with request.app.state.hot.atomic() as cursor:
            lease = await leases.lease_query(
                cursor=cursor,
                labeller_id=caller.id,
                env_name=body.env,
                run=body.run,
                seconds=seconds,
                now=time.time(),
                token_digest=digest,
            )
    except leases.TokenRefused:
        raise await request.app.state.tokens.refusal(digest) from None
    return Response(status_code=204) if lease is None else _json(lease)


@router.post(
    "/queries/{query_id:int}/answer",
    response_model=AnswerPublic,
    status_code=201,
    responses=errors(403, 404, 409, body=True),
    openapi_extra=_body_schema(AnswerCreate),
)
async def answer_query(query_id: IdPath, request: Request) -> Response:
    """Answer a query you hold a live lease on; a second answer, a lost lease or a withdrawn
    query is a 409.

    With ``lease_next`` the reply's ``next`` is your next lease in the same env (or null).
    """
    caller = authorize(request, "labeller")
    body = await parse_body(request, AnswerCreate)
    lease_seconds = request.app.state.settings.lease_seconds if body.lease_next else None
    digest = getattr(request.state, DEFERRED_DIGEST, None)
    try:
        async with request.app.state.hot.atomic() as cursor:
            answer = await leases.answer_query(
                cursor=cursor,
                labeller_id=caller.id,
                labeller_name=caller.name,
                query_id=query_id,
                choice=body.choice,
                seconds=body.seconds,
                now=time.time(),
                lease_next_seconds=lease_seconds,
                next_run=body.next_run,
                token_digest=digest,
            )
    except leases.TokenRefused:
        raise await request.app.state.tokens.refusal(digest) from None
    return _json(answer, status_code=201)


_LEASE_PATH = API_PREFIX + "/queries/lease"
# The ids IdPath admits have no leading zero and at most 10 digits (MAX_INT is checked too).
_ANSWER_PATH = re.compile(re.escape(API_PREFIX) + r"/queries/([1-9][0-9]{0,9})/answer")


class FastLane:
    """ASGI middleware (inside `server.gate`): ``POST /queries/lease`` and
    ``POST /queries/{id}/answer`` go straight to their route functions, and an exception they
    raise to the app's own handler for it, as FastAPI's exception middleware would do."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "POST":
            await self.app(scope, receive, send)
            return
        query_id = None
        if scope["path"] != _LEASE_PATH:
            matched = _ANSWER_PATH.fullmatch(scope["path"])
            if matched is None or int(matched[1]) > MAX_INT:
                await self.app(scope, receive, send)
                return
            query_id = int(matched[1])
        request = Request(scope, receive)
        try:
            if query_id is None:
                response = await lease_query(request)
            else:
                response = await answer_query(query_id, request)
        except Exception as error:
            response = await _handled(request, error)
        await response(scope, receive, send)


async def _handled(request: Request, error: Exception) -> Response:
    """The response of the app's handler for ``error`` (found as Starlette finds it: by
    status code for an HTTP exception, else by class); re-raised if there is none."""
    handlers: dict[Any, Any] = request.app.exception_handlers
    handler = handlers.get(error.status_code) if isinstance(error, HTTPException) else None
    if handler is None:
        handler = next((handlers[kind] for kind in type(error).__mro__ if kind in handlers), None)
    if handler is None:
        raise error
    if inspect.iscoroutinefunction(handler):
        response: Response = await handler(request, error)
    else:
        response = await run_in_threadpool(handler, request, error)
    return response
