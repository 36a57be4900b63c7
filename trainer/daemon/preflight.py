"""Checks made before any work starts, each failing with one line that says what to fix.

Unknown env, a token the server rejects or that lacks the trainer role, and an env missing on
the server (with ``--no-register``) or registered there with different arrays are all errors of
the operator, so they stop the daemon at once instead of being retried.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar

from server.arrays import EnvArraySpec
from server.client import LeopardAPIError, LeopardClient
from server.schemas import EnvPublic, WhoAmI

T = TypeVar("T")
Retry = Callable[[str, Callable[[], T]], T]

TRAINER_ROLES = ("trainer", "admin")
HTTP_UNAUTHORIZED = 401
HTTP_NOT_FOUND = 404


class StartupError(Exception):
    """A configuration the daemon cannot run with; the message is one line for the operator."""


def check_token(client: LeopardClient, retry: Retry[WhoAmI]) -> WhoAmI:
    """Who the token belongs to; it must carry the trainer or admin role."""
    try:
        me = retry("token check", client.whoami)
    except LeopardAPIError as error:
        if error.status_code == HTTP_UNAUTHORIZED:
            raise StartupError(
                f"the server at {client.base_url} rejected the token ({error.detail}); "
                "create one with `leopard token create --role trainer`"
            ) from error
        raise
    if me.role not in TRAINER_ROLES:
        raise StartupError(
            f"the token belongs to '{me.name}' with role {me.role}; "
            "the trainer needs a trainer or admin token"
        )
    return me


def ensure_env(
    client: LeopardClient,
    retry: Retry[EnvPublic],
    *,
    env: str,
    spec: EnvArraySpec,
    fragment_length: int,
    register: bool,
    registration: Mapping[str, Any] | None = None,
) -> EnvPublic:
    """The env as the server knows it, registering it first if allowed.

    Args:
        client: authenticated with a trainer or admin token.
        retry: runs a request with backoff while the server is away.
        env: the env's name on the server (its leopard gym id).
        spec: the arrays this trainer's env produces.
        fragment_length: registered with the env when the daemon registers it.
        register: whether a missing env may be registered.
        registration: how other processes make the env (`LeopardClient.create_env`'s
            ``gym_id``, ``entry_point``, ``env_package``, ``kwargs``, ``task``,
            ``render_path``); default: the name is the gym id.

    Raises:
        StartupError: the env is missing and may not be registered, or its registered arrays
            differ from this trainer's.
    """
    try:
        public = retry("env lookup", lambda: client.get_env(env))
    except LeopardAPIError as error:
        if error.status_code != HTTP_NOT_FOUND:
            raise
        if not register:
            raise StartupError(
                f"env '{env}' is not registered on the server at {client.base_url}; "
                "run without --no-register to register it"
            ) from error
        how = dict(registration or {"gym_id": env})
        public = retry(
            "env registration",
            lambda: client.create_env(env, spec, fragment_length=fragment_length, **how),
        )
    if public.array_spec() != spec:
        raise StartupError(
            f"env '{env}' is registered on the server with different arrays than this trainer's "
            f"version of it produces (server: {public.array_spec().model_dump()}, "
            f"trainer: {spec.model_dump()})"
        )
    return public
