"""``leopard server``, ``leopard db upgrade``, ``leopard token create|list|revoke`` and
``leopard import``."""

from __future__ import annotations

import argparse
import os
import re
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import timedelta
from pathlib import Path
from typing import Any

DB_HELP = "SQLAlchemy URL (default: LEOPARD_DATABASE_URL or a SQLite file in LEOPARD_DATA_DIR)"
_DURATION = re.compile(r"^(\d+)([dhm])$")


def _settings(db: str | None) -> Any:
    from server.config import Settings

    return Settings(database_url=db) if db else Settings()


def _usable_url(db: str | None, command: str) -> str:
    """The database URL in use, checked (driver, connection); a bad one exits 2 with one line."""
    from server.dbcheck import DatabaseUnusable, check_database

    url = str(_settings(db).db_url)
    try:
        check_database(url)
    except DatabaseUnusable as error:
        print(f"leopard {command}: {error}", file=sys.stderr)
        raise SystemExit(2) from error
    return url


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from server.app import create_app
    from server.db import UnsupportedDatabase
    from server.migrate import SchemaError

    if args.workers < 1:
        print("leopard server: --workers must be at least 1", file=sys.stderr)
        return 2
    if not 0 < args.port < 65536:  # uvicorn would wait forever on a port it cannot bind
        print(f"leopard server: --port must lie in 1..65535, got {args.port}", file=sys.stderr)
        return 2
    _usable_url(args.db, "server")
    settings = _settings(args.db)
    try:
        app = create_app(settings)  # checks the schema once, here, before any worker starts
    except (SchemaError, UnsupportedDatabase) as error:
        print(f"leopard server: {error}", file=sys.stderr)
        return 2
    options: dict[str, Any] = {
        "host": args.host,
        "port": args.port,
        "log_level": args.log_level,
        "access_log": False,
    }
    if args.workers == 1:
        uvicorn.run(app, **options)
        return 0
    # Worker processes build their own app from the environment.
    os.environ["LEOPARD_DATABASE_URL"] = settings.db_url
    uvicorn.run("server.app:app_from_environment", factory=True, workers=args.workers, **options)
    return 0


def _upgrade(args: argparse.Namespace) -> int:
    from server.migrate import head_revision, upgrade

    url = _usable_url(args.db, "db upgrade")
    upgrade(url)
    print(f"database at revision {head_revision()}")
    return 0


@contextmanager
def _session(db: str | None, command: str) -> Iterator[Any]:
    """A committed write session on a database at the current schema; errors exit 2."""
    from server.db import Database
    from server.errors import APIError
    from server.export import ArchiveError
    from server.migrate import SchemaError, require_current_schema

    database = Database(_usable_url(db, command))
    try:
        require_current_schema(database.engine)
        with database.writer() as session:
            yield session
            session.commit()
    except (SchemaError, ArchiveError, APIError, OSError, LookupError, ValueError) as error:
        print(f"leopard {command}: {error}", file=sys.stderr)
        raise SystemExit(2) from error
    finally:
        database.dispose()


def _expiry(text: str | None) -> Any:
    from server.models import utcnow

    if text is None:
        return None
    match = _DURATION.match(text)
    if match is None:
        raise ValueError(f"--expires-in {text!r}: give a number and d, h or m, e.g. 30d")
    unit = {"d": "days", "h": "hours", "m": "minutes"}[match.group(2)]
    return utcnow() + timedelta(**{unit: int(match.group(1))})


def _create_token(args: argparse.Namespace) -> int:
    from server.tokens import issue_token

    with _session(args.db, "token create") as session:
        created = issue_token(
            session=session, name=args.name, role=args.role, expires_at=_expiry(args.expires_in)
        )
    print(created.token)
    return 0


def _row(token: Any) -> str:
    expires = token.expires_at.isoformat(timespec="seconds") if token.expires_at else "never"
    state = "active" if token.active else ("revoked" if token.revoked_at else "expired")
    return (
        f"{token.id:>5}  {token.prefix or '(old)':<10}  {token.labeller:<24} {token.role:<8} "
        f"{token.created_at.isoformat(timespec='seconds')}  {expires:<25}  {state}"
    )


def _list_tokens(args: argparse.Namespace) -> int:
    from server.tokens import list_tokens

    with _session(args.db, "token list") as session:
        rows = list_tokens(session=session)
    print(
        f"{'id':>5}  {'prefix':<10}  {'labeller':<24} {'role':<8} {'created':<25}  "
        f"{'expires':<25}  state"
    )
    for token in rows:
        print(_row(token))
    return 0


def _revoke_tokens(args: argparse.Namespace) -> int:
    from server.tokens import revoke_tokens

    with _session(args.db, "token revoke") as session:
        revoked = revoke_tokens(session=session, target=args.target)
    for token in revoked:
        print(f"revoked {token.prefix or token.id} of {token.labeller} ({token.role})")
    return 0


def _import(args: argparse.Namespace) -> int:
    from server.importer import import_archive

    settings = _settings(args.db)
    with _session(args.db, "import") as session:
        data = Path(args.archive).read_bytes()
        result = import_archive(session=session, data=data, max_inflated=settings.max_archive_bytes)
    print(f"imported env {result.env}: {result.counts}")
    return 0


def _command(parent: Any, name: str, help_text: str, handler: Callable[..., int]) -> Any:
    command = parent.add_parser(name, help=help_text)
    command.add_argument("--db", help=DB_HELP)
    command.set_defaults(handler=handler)
    return command


def register(subparsers: Any) -> None:
    """Add the server's commands to the ``leopard`` parser."""
    serve = _command(subparsers, "server", "run the feedback server (uvicorn)", _serve)
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument(
        "--workers", type=int, default=1, help="server processes (see README: many labellers)"
    )
    serve.add_argument("--log-level", default="warning")

    db = subparsers.add_parser("db", help="database maintenance")
    db_commands = db.add_subparsers(title="db commands", metavar="COMMAND", required=True)
    _command(db_commands, "upgrade", "migrate the database to the latest schema", _upgrade)

    token = subparsers.add_parser("token", help="API tokens")
    token_commands = token.add_subparsers(title="token commands", metavar="COMMAND", required=True)
    create = _command(token_commands, "create", "create a token and print it once", _create_token)
    create.add_argument("--role", required=True, choices=["labeller", "trainer", "admin"])
    create.add_argument("--name", required=True, help="who holds it (created if new)")
    create.add_argument("--expires-in", help="e.g. 30d, 12h or 90m (default: never)")
    _command(
        token_commands, "list", "list tokens (prefix, holder, role, expiry, state)", _list_tokens
    )
    revoke = _command(
        token_commands, "revoke", "revoke a labeller's tokens or one token", _revoke_tokens
    )
    revoke.add_argument("target", help="a labeller's name (all their tokens) or a token prefix")

    importer = _command(subparsers, "import", "import an env archive made by the export", _import)
    importer.add_argument("archive", help="path of the .zip written by GET /api/v1/export")
