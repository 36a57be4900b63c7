"""Domain errors raised by the data layer; the app turns each into ``{"detail": ...}``."""

from __future__ import annotations


class APIError(Exception):
    """A request the server refuses; ``status_code`` is the HTTP status sent back."""

    status_code = 400

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class BadRequest(APIError):
    status_code = 400


class Unauthorized(APIError):
    status_code = 401


class Forbidden(APIError):
    status_code = 403


class NotFound(APIError):
    status_code = 404


class Conflict(APIError):
    status_code = 409


class TooLarge(APIError):
    status_code = 413


class Unprocessable(APIError):
    status_code = 422
