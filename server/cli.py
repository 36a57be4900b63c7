"""``leopard server``, ``leopard db upgrade``, ``leopard token create`` and ``leopard import``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

DB_HELP = "SQLAlchemy URL (default: LEOPARD_DATABASE_URL or a SQLite file in LEOPARD_DATA_DIR)"


def _settings(db: str | None) -> Any:
    from server.config import Settings

    return Settings(database_url=db) if db else Settings()


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from server.app import create_app
    from server.migrate import SchemaError

    try:
        app = create_app(_settings(args.db))
    except SchemaError as error:
        print(f"leopard server: {error}", file=sys.stderr)
        return 2
    uvicorn.run(app, host=args.host, port=args.port, log_level=args.log_level, access_log=False)
    return 0


def _upgrade(args: argparse.Namespace) -> int:
    from server.migrate import head_revision, upgrade

    url = _settings(args.db).db_url
    upgrade(url)
    print(f"database at revision {head_revision()}")
    return 0


def _create_token(args: argparse.Namespace) -> int:
    from server.db import Database
    from server.migrate import SchemaError, require_current_schema
    from server.tokens import create_token

    database = Database(_settings(args.db).db_url)
    try:
        require_current_schema(database.engine)
        with database.writer() as session:
            token = create_token(session=session, name=args.name, role=args.role)
            session.commit()
    except (SchemaError, ValueError) as error:
        print(f"leopard token create: {error}", file=sys.stderr)
        return 2
    finally:
        database.dispose()
    print(token)
    return 0


def _import(args: argparse.Namespace) -> int:
    from server.db import Database
    from server.errors import APIError
    from server.export import ArchiveError
    from server.importer import import_archive
    from server.migrate import SchemaError, require_current_schema

    database = Database(_settings(args.db).db_url)
    try:
        require_current_schema(database.engine)
        with database.writer() as session:
            result = import_archive(session=session, data=Path(args.archive).read_bytes())
            session.commit()
    except (SchemaError, ArchiveError, APIError, OSError) as error:
        print(f"leopard import: {error}", file=sys.stderr)
        return 2
    finally:
        database.dispose()
    print(f"imported env {result.env}: {result.counts}")
    return 0


def register(subparsers: Any) -> None:
    """Add the server's commands to the ``leopard`` parser."""
    serve = subparsers.add_parser("server", help="run the feedback server (uvicorn)")
    serve.add_argument("--db", help=DB_HELP)
    serve.add_argument("--host", default="127.0.0.1")
    serve.add_argument("--port", type=int, default=8000)
    serve.add_argument("--log-level", default="warning")
    serve.set_defaults(handler=_serve)

    db = subparsers.add_parser("db", help="database maintenance")
    db_commands = db.add_subparsers(title="db commands", metavar="COMMAND", required=True)
    upgrade = db_commands.add_parser("upgrade", help="migrate the database to the latest schema")
    upgrade.add_argument("--db", help=DB_HELP)
    upgrade.set_defaults(handler=_upgrade)

    token = subparsers.add_parser("token", help="API tokens")
    token_commands = token.add_subparsers(title="token commands", metavar="COMMAND", required=True)
    create = token_commands.add_parser("create", help="create a token and print it once")
    create.add_argument("--role", required=True, choices=["labeller", "trainer", "admin"])
    create.add_argument("--name", required=True, help="who holds it (created if new)")
    create.add_argument("--db", help=DB_HELP)
    create.set_defaults(handler=_create_token)

    importer = subparsers.add_parser("import", help="import an env archive made by the export")
    importer.add_argument("archive", help="path of the .zip written by GET /api/v1/export")
    importer.add_argument("--db", help=DB_HELP)
    importer.set_defaults(handler=_import)
