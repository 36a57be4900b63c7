"""Alembic, driven from the installed ``migrations`` package (never from the cwd)."""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

import migrations


class SchemaError(RuntimeError):
    """The database is not at the schema this code expects; the message says what to run."""


def alembic_config(url: str) -> Config:
    config = Config()
    config.set_main_option("script_location", str(Path(migrations.__file__).parent))
    config.attributes["database_url"] = url
    return config


def upgrade(url: str, revision: str = "head") -> None:
    """Migrate the database at ``url`` to ``revision``."""
    command.upgrade(alembic_config(url), revision)


def head_revision() -> str:
    head = ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()
    assert head is not None, "the migrations package holds no revision"
    return head


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def require_current_schema(engine: Engine) -> None:
    """Refuse an unmigrated, older or newer database, naming the command that fixes it."""
    url = engine.url.render_as_string(hide_password=True)
    current, head = current_revision(engine), head_revision()
    if current == head:
        return
    scripts = ScriptDirectory.from_config(alembic_config(url))
    known = {script.revision for script in scripts.walk_revisions()}
    if current is None:
        raise SchemaError(f"database {url} is not migrated; run: leopard db upgrade --db '{url}'")
    if current not in known:
        raise SchemaError(
            f"database {url} is at revision {current}, newer than this leopard ({head}); "
            "upgrade leopard (pip install -U leopard) before starting the server"
        )
    raise SchemaError(
        f"database {url} is at revision {current}, older than {head}; "
        f"run: leopard db upgrade --db '{url}'"
    )
