"""Plain-words messages for everything that can go wrong between the page and the server.

The page never shows a stack trace: each failure becomes one sentence saying what happened and
what the page is doing about it (it keeps retrying, so it recovers when the cause goes away).
"""

from __future__ import annotations

from server.client import LeopardAPIError, ServerUnavailable


class TokenMissing(Exception):
    """No token was given on the command line nor remembered by this browser."""


def describe(error: BaseException, *, server_url: str = "the server") -> str:
    """One plain sentence (markdown) describing ``error`` for the person at the page."""
    if isinstance(error, ServerUnavailable):
        return (
            f"**Cannot reach the feedback server** at `{server_url}`. "
            "Retrying every few seconds; this page recovers by itself once it is back."
        )
    if isinstance(error, TokenMissing):
        return "**Please enter your labeller token** (ask whoever runs the server for one)."
    if isinstance(error, LeopardAPIError):
        if error.status_code == 401:
            return (
                "**Your token was rejected** by the server. Enter a valid token below "
                "(`leopard token create --role labeller --name YOU` makes one)."
            )
        if error.status_code == 403:
            return f"**This token may not do that** ({error.detail})."
        return f"**The server refused:** {error.detail}"
    return f"**Something went wrong:** {type(error).__name__}: {error}"


def is_auth_error(error: BaseException) -> bool:
    """Whether ``error`` means the token is missing or wrong (the person must act)."""
    if isinstance(error, TokenMissing):
        return True
    return isinstance(error, LeopardAPIError) and error.status_code == 401
