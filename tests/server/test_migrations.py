"""Migrations, the refusal to serve an unmigrated or newer database, and the CLI commands."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from alembic import command
from sqlalchemy import text

from server.arrays import encode_npz
from server.client import LeopardClient
from server.db import Database
from server.migrate import (
    SchemaError,
    alembic_config,
    current_revision,
    head_revision,
    require_current_schema,
    upgrade,
)
from server.models import Base
from tests.support.server_process import (
    ServerProcess,
    database_kinds,
    free_port,
    temporary_database,
)


def leopard(*args: str) -> subprocess.CompletedProcess[str]:
    command = [sys.executable, "-m", "leopard.cli", *args]
    return subprocess.run(command, capture_output=True, text=True, check=False, timeout=120)


def test_upgrade_creates_every_model_table(database_url: str) -> None:
    database = Database(database_url)
    with database.engine.connect() as connection:
        assert current_revision(database.engine) == head_revision()
        for table in Base.metadata.tables:
            assert connection.execute(text(f"SELECT count(*) FROM {table}")).scalar() == 0
    database.dispose()


def test_server_refuses_an_unmigrated_database_naming_the_command(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'fresh.db'}"
    result = leopard("server", "--db", url, "--port", str(free_port()))
    assert result.returncode == 2
    assert "not migrated" in result.stderr and "leopard db upgrade" in result.stderr


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--port", "99999"], "--port must lie in 1..65535, got 99999"),
        (["--workers", "0"], "--workers must be at least 1"),
    ],
)
def test_server_refuses_a_port_or_workers_it_cannot_use(
    tmp_path: Path, flags: list[str], expected: str
) -> None:
    """uvicorn waited forever, silent, on port 99999."""
    result = leopard("server", "--db", f"sqlite:///{tmp_path / 'x.db'}", *flags)
    assert result.returncode == 2
    assert result.stderr.strip() == f"leopard server: {expected}"


def test_server_refuses_a_newer_database(tmp_path: Path) -> None:
    with temporary_database(tmp_path) as url:
        database = Database(url)
        with database.writer() as session:
            session.execute(text("UPDATE alembic_version SET version_num = 'f00d'"))
            session.commit()
        with pytest.raises(SchemaError, match="newer than this leopard"):
            require_current_schema(database.engine)
        database.dispose()


def test_cli_upgrade_token_and_serve(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    upgraded = leopard("db", "upgrade", "--db", url)
    assert upgraded.returncode == 0, upgraded.stderr
    created = leopard("token", "create", "--role", "admin", "--name", "root", "--db", url)
    assert created.returncode == 0, created.stderr
    token = created.stdout.strip()
    stored = Database(url)
    with stored.engine.connect() as connection:
        hashes = connection.execute(text("SELECT token_hash FROM tokens")).scalars().all()
    stored.dispose()
    assert token not in hashes and len(hashes) == 1
    clash = leopard("token", "create", "--role", "trainer", "--name", "root", "--db", url)
    assert clash.returncode == 2 and "already exists with role admin" in clash.stderr
    server = ServerProcess(url)
    server.start()
    try:
        assert LeopardClient(server.url, token).whoami().role == "admin"
    finally:
        server.stop()


def test_data_dir_holds_the_default_database(tmp_path: Path) -> None:
    from server.config import Settings

    settings = Settings(data_dir=tmp_path / "data")
    assert settings.db_url == f"sqlite:///{(tmp_path / 'data' / 'leopard.db').resolve()}"


@pytest.mark.parametrize("kind", database_kinds())
def test_upgrading_a_filled_0001_database_keeps_cursors_and_fills_true_returns(
    tmp_path: Path, kind: str
) -> None:
    with temporary_database(tmp_path, kind=kind, migrate=False) as url:
        upgrade(url, "0001")
        rewards = np.array([1.0, 2.5, -0.5])
        blob = encode_npz(
            {"observations": np.zeros((4, 3)), "actions": np.zeros(3), "rewards": rewards}
        )
        database = Database(url)
        stamp = "2026-01-01 00:00:00.000000"
        with database.writer() as session:
            for sql, params in (
                (
                    "INSERT INTO labellers (name, role, created_at) VALUES ('ann', 'labeller', :t)",
                    {},
                ),
                (
                    "INSERT INTO envs (name, gym_id, kwargs, horizon, fragment_length, spec, "
                    "created_at) VALUES ('e', 'E-v0', '{}', 10, 2, '{}', :t)",
                    {},
                ),
                ("INSERT INTO blobs (sha256, size, data) VALUES ('x', 1, :data)", {"data": blob}),
                (
                    "INSERT INTO demonstrations (env_id, polarity, uploader_id, note, length, "
                    "blob_id, created_at) VALUES (1, 'positive', 1, '', 3, 1, :t)",
                    {},
                ),
                *[
                    (
                        "INSERT INTO feedback_events (env_id, kind, ref_id) "
                        "VALUES (1, 'demonstration', 1)",
                        {},
                    )
                    for _ in range(3)
                ],
            ):
                session.execute(text(sql), {"t": stamp} | params)
            session.commit()
        upgrade(url)
        with database.engine.connect() as connection:
            events = connection.execute(text("SELECT id, seq FROM feedback_events")).all()
            true_return = connection.execute(
                text("SELECT true_return FROM demonstrations")
            ).scalar()
        database.dispose()
        assert [seq for _id, seq in events] == [event_id for event_id, _seq in events]
        assert true_return == pytest.approx(float(rewards.sum()))
        command.downgrade(alembic_config(url), "0001")
        upgrade(url)
