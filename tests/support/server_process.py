"""Real feedback-server processes for tests: a migrated database, tokens, a free port.

Other packages' end-to-end tests reuse this::

    from tests.support.server_process import running_server, temporary_database

    with temporary_database(tmp_path) as url, running_server(url) as server:
        trainer = server.client("trainer")
        labeller = server.client("labeller")

``temporary_database(tmp_path, kind="postgresql")`` makes a fresh PostgreSQL database on the
cluster named by ``LEOPARD_TEST_DATABASE_URL`` (and drops it afterwards).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import uuid
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from sqlalchemy import create_engine, text
from sqlalchemy.engine import make_url

from server.client import LeopardClient
from server.db import Database
from server.migrate import upgrade
from server.tokens import create_token as _create_token
from tests.support.processes import stop_process, wait_until_answering

POSTGRES_VARIABLE = "LEOPARD_TEST_DATABASE_URL"
ROLES = ("labeller", "trainer", "admin")


def database_kinds() -> list[str]:
    """``sqlite`` always, ``postgresql`` too when ``LEOPARD_TEST_DATABASE_URL`` is set."""
    return ["sqlite", "postgresql"] if os.environ.get(POSTGRES_VARIABLE) else ["sqlite"]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def create_token(db_url: str, *, role: str, name: str) -> str:
    """A new token for ``name`` with ``role``, written straight into the database."""
    database = Database(db_url)
    try:
        with database.writer() as session:
            token = _create_token(session=session, name=name, role=role)
            session.commit()
    finally:
        database.dispose()
    return token


@contextmanager
def _postgres_database() -> Iterator[str]:
    admin_url = make_url(os.environ[POSTGRES_VARIABLE])
    name = f"leopard_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(admin_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as connection:
            connection.execute(text(f'CREATE DATABASE "{name}"'))
        yield admin_url.set(database=name).render_as_string(hide_password=False)
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    finally:
        admin.dispose()


@contextmanager
def temporary_database(
    directory: Path, *, kind: str = "sqlite", migrate: bool = True
) -> Iterator[str]:
    """A fresh database URL (migrated to head unless ``migrate=False``), removed afterwards."""
    if kind == "sqlite":
        url = f"sqlite:///{directory / f'leopard-{uuid.uuid4().hex[:8]}.db'}"
        if migrate:
            upgrade(url)
        yield url
        return
    if kind != "postgresql":
        raise ValueError(f"unknown database kind {kind!r}; use sqlite or postgresql")
    with _postgres_database() as url:
        if migrate:
            upgrade(url)
        yield url


@dataclass
class ServerProcess:
    """A ``leopard server`` subprocess; ``tokens`` maps each role to a token for it."""

    db_url: str
    port: int = field(default_factory=free_port)
    environment: Mapping[str, str] = field(default_factory=dict)
    log_path: Path | None = None
    tokens: dict[str, str] = field(default_factory=dict)
    process: subprocess.Popen[bytes] | None = None
    workers: int = 1  # uvicorn worker processes (``--workers``)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, *, timeout: float = 60.0) -> None:
        """Start the process and wait until ``/api/v1/health`` answers."""
        command = [sys.executable, "-m", "leopard.cli", "server", "--db", self.db_url]
        command += ["--host", "127.0.0.1", "--port", str(self.port)]
        command += ["--workers", str(self.workers)]
        log = open(self.log_path, "ab") if self.log_path else subprocess.DEVNULL  # noqa: SIM115
        self.process = subprocess.Popen(
            command, env={**os.environ, **self.environment}, stdout=log, stderr=log
        )
        wait_until_answering(
            self.process, self.url + "/api/v1/health", name="leopard server", timeout=timeout
        )

    def stop(self) -> None:
        """SIGTERM and wait (SIGKILL after 10 s)."""
        if self.process is not None:
            stop_process(self.process)
            self.process = None

    def kill(self) -> None:
        """SIGKILL: no shutdown code runs."""
        if self.process is not None:
            self.process.send_signal(signal.SIGKILL)
            self.process.wait()
            self.process = None

    def token(self, role: str, name: str | None = None) -> str:
        """A new token (a new person unless ``name`` is known) with ``role``."""
        return create_token(self.db_url, role=role, name=name or f"{role}-{uuid.uuid4().hex[:8]}")

    def client(self, role_or_token: str = "admin", *, timeout: float = 10.0) -> LeopardClient:
        """A client authenticated as the shared token of a role, or with a given token."""
        token = self.tokens.get(role_or_token, role_or_token)
        return LeopardClient(self.url, token, timeout=timeout)


@contextmanager
def running_server(
    db_url: str,
    *,
    environment: Mapping[str, str] | None = None,
    log_path: Path | None = None,
    workers: int = 1,
) -> Iterator[ServerProcess]:
    """Start ``leopard server`` on a migrated database with one token per role; stop it after."""
    server = ServerProcess(
        db_url, environment=dict(environment or {}), log_path=log_path, workers=workers
    )
    server.tokens = {role: server.token(role, f"test-{role}") for role in ROLES}
    server.start()
    try:
        yield server
    finally:
        server.stop()


def table_counts(db_url: str) -> dict[str, int]:
    """Rows in every table of the server's schema (to check that a refusal stored nothing)."""
    from sqlalchemy import func, select

    from server.models import Base

    database = Database(db_url)
    try:
        with database.reader() as session:
            return {
                name: int(session.scalar(select(func.count()).select_from(table)) or 0)
                for name, table in Base.metadata.tables.items()
            }
    finally:
        database.dispose()
