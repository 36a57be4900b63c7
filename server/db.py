"""Database engine and sessions: SQLite (WAL, foreign keys, busy timeout) or any SQLAlchemy URL.

Writers on SQLite open their transaction with ``BEGIN IMMEDIATE``: taking the write lock up front
means two writers never both hold a read lock and deadlock when upgrading it, and the busy
timeout then simply queues them.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import Connection, Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

WRITE_OPTION = "leopard_write"


def is_sqlite(url: str) -> bool:
    """Whether a SQLAlchemy URL names a SQLite database."""
    return make_url(url).get_backend_name() == "sqlite"


def is_sqlite_file(url: str) -> bool:
    """Whether ``url`` names a SQLite database in a file (not in memory)."""
    parsed = make_url(url)
    database = parsed.database or ""
    return parsed.get_backend_name() == "sqlite" and database not in ("", ":memory:")


def _configure_sqlite(engine: Engine, busy_timeout_ms: int, autocheckpoint: bool) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # Autocommit at the driver level: the "begin" hook below emits BEGIN itself.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        # WAL with NORMAL survives a killed process; only an OS crash may lose the last commits.
        cursor.execute("PRAGMA synchronous=NORMAL")
        if not autocheckpoint:
            cursor.execute("PRAGMA wal_autocheckpoint=0")  # server.checkpoint does it instead
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Connection) -> None:
        write = connection.get_execution_options().get(WRITE_OPTION, False)
        connection.exec_driver_sql("BEGIN IMMEDIATE" if write else "BEGIN")


def make_engine(url: str, *, busy_timeout_ms: int = 10_000, autocheckpoint: bool = True) -> Engine:
    """Create an engine for ``url``; a SQLite file's directory is created if missing.

    ``autocheckpoint=False`` leaves WAL checkpoints to `server.checkpoint.WalCheckpointer`.
    """
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20)
    database = parsed.database or ""
    if database and database != ":memory:" and not database.startswith("file:"):
        Path(database).parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(
        url,
        connect_args={"check_same_thread": False, "timeout": busy_timeout_ms / 1000},
        pool_size=8,
        max_overflow=8,
    )
    _configure_sqlite(engine, busy_timeout_ms, autocheckpoint)
    return engine


class Database:
    """An engine plus the two session factories the API uses (readers and writers)."""

    def __init__(
        self, url: str, *, busy_timeout_ms: int = 10_000, autocheckpoint: bool = True
    ) -> None:
        self.url = url
        self.engine = make_engine(
            url, busy_timeout_ms=busy_timeout_ms, autocheckpoint=autocheckpoint
        )
        self.is_sqlite = is_sqlite(url)
        self._read = sessionmaker(self.engine, expire_on_commit=False)
        writer = self.engine.execution_options(**{WRITE_OPTION: True})
        self._write = sessionmaker(writer, expire_on_commit=False)

    def reader(self) -> Session:
        """A session for requests that only read."""
        return self._read()

    def writer(self) -> Session:
        """A session whose transaction takes the write lock first (SQLite ``BEGIN IMMEDIATE``)."""
        return self._write()

    @contextmanager
    def transaction(self) -> Iterator[Session]:
        """A write session whose transaction commits at the end of the block (or rolls back).

        The API runs its database work on the event loop; the transaction must end before the
        request awaits anything, or another request would wait on the SQLite write lock while
        blocking the loop that has to release it.
        """
        with self.writer() as session, session.begin():
            yield session

    def dispose(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()
