"""Every failure becomes one plain sentence; the token form shows only when the token is wrong."""

from __future__ import annotations

import pytest

from server.client import LeopardAPIError, ServerUnavailable
from webui.errors import TokenMissing, describe, is_auth_error


@pytest.mark.parametrize(
    ("error", "words", "auth"),
    [
        (ServerUnavailable("GET http://x/api/v1/whoami: refused"), "Cannot reach", False),
        (LeopardAPIError(401, "invalid token"), "token was rejected", True),
        (LeopardAPIError(403, "needs the trainer role"), "needs the trainer role", False),
        (LeopardAPIError(409, "query 3 is not leased to you"), "query 3 is not leased", False),
        (TokenMissing(), "enter your labeller token", True),
        (RuntimeError("disk full"), "RuntimeError: disk full", False),
    ],
)
def test_errors_read_as_one_sentence(error: Exception, words: str, auth: bool) -> None:
    message = describe(error, server_url="http://127.0.0.1:8000")
    assert words in message
    assert "\n" not in message and "Traceback" not in message
    assert is_auth_error(error) is auth


def test_unreachable_server_names_its_address() -> None:
    assert "http://10.0.0.5:8000" in describe(
        ServerUnavailable("x"), server_url="http://10.0.0.5:8000"
    )
