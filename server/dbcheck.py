"""Checking a database URL before anything uses it, so that a mistake costs one line, not a
traceback: `check_database` parses the URL, loads its driver and opens one connection."""

from __future__ import annotations

from sqlalchemy import create_engine, text
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, NoSuchModuleError, SQLAlchemyError

from server.db import SUPPORTED_BACKENDS, make_engine

CONNECT_TIMEOUT_S = 5
EXAMPLES = "e.g. sqlite:///leopard-data/leopard.db or postgresql+psycopg://user:password@host/db"


class DatabaseUnusable(ValueError):
    """The database URL cannot be used; the message is one line that says why."""


def check_database(url: str) -> None:
    """Raise `DatabaseUnusable` unless ``url`` names a reachable SQLite or PostgreSQL database.

    A PostgreSQL server that does not answer within `CONNECT_TIMEOUT_S` counts as unreachable.
    """
    parsed = _parse(url)
    shown = parsed.render_as_string(hide_password=True)
    backend = parsed.get_backend_name()
    if backend not in SUPPORTED_BACKENDS:
        raise DatabaseUnusable(
            f"database backend {backend!r} of {shown} is not supported; use sqlite or postgresql "
            f"({EXAMPLES})"
        )
    try:
        parsed.get_dialect().import_dbapi()
    except (NoSuchModuleError, ImportError) as error:
        raise DatabaseUnusable(
            f"the database driver {parsed.drivername!r} of {shown} is not installed; "
            "for PostgreSQL use postgresql+psycopg://..."
        ) from error
    try:
        _connect_once(parsed)
    except (SQLAlchemyError, OSError) as error:
        raise DatabaseUnusable(f"cannot open the database {shown}: {_first_line(error)}") from error


def _parse(url: str) -> URL:
    try:
        return make_url(url)
    except (ArgumentError, ValueError) as error:
        raise DatabaseUnusable(f"{url!r} is not a database URL ({EXAMPLES})") from error


def _connect_once(url: URL) -> None:
    if url.get_backend_name() == "postgresql":
        engine = create_engine(url, connect_args={"connect_timeout": CONNECT_TIMEOUT_S})
    else:
        engine = make_engine(url.render_as_string(hide_password=False))  # creates the directory
    try:
        with engine.connect() as connection:
            connection.execute(text("SELECT 1"))
    finally:
        engine.dispose()


def _first_line(error: BaseException) -> str:
    """The driver's own message (SQLAlchemy wraps it with a background link)."""
    cause = getattr(error, "orig", None) or error
    lines = [line.strip() for line in str(cause).splitlines() if line.strip()]
    return lines[0] if lines else type(cause).__name__
