"""A dedicated DBAPI connection for the labelling hot path (lease and answer).

Each lease or answer is a tiny write transaction. Checking a connection out of SQLAlchemy's
pool, wrapping it in a Session and executing through the engine cost several times more CPU
than SQLite's own work (about 1 ms against 0.2 ms per label round trip), so these two calls
run prepared SQL text straight on one long-lived DBAPI connection. The connection comes from
the engine, so it carries the same pragmas (WAL, foreign keys, busy timeout).

The API calls it from the event loop only; a lock still guards it so that a stray call from
another thread waits instead of interleaving statements.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from datetime import datetime
from typing import Any

from sqlalchemy import Engine

from server.models import UTCDateTime


class SQL:
    """One statement written with ``:name`` parameters, also spelt for psycopg (``%(name)s``)."""

    def __init__(self, sql: str) -> None:
        self.text = {"sqlite": sql, "postgresql": re.sub(r":(\w+)", r"%(\1)s", sql)}


class Cursor:
    """Runs `SQL` statements on a DBAPI cursor inside an open transaction."""

    def __init__(self, cursor: Any, dialect: str, stamp: Callable[[datetime], Any]) -> None:
        self._cursor = cursor
        self.dialect = dialect
        self.stamp = stamp  # a datetime as this backend stores it (see models.UTCDateTime)

    def run(self, statement: SQL, params: dict[str, Any]) -> Any:
        self._cursor.execute(statement.text[self.dialect], params)
        return self._cursor

    def one(self, statement: SQL, params: dict[str, Any]) -> Any:
        return self.run(statement, params).fetchone()


class HotConnection:
    """One long-lived connection whose `transaction` commits or rolls back as a block."""

    def __init__(self, engine: Engine) -> None:
        self._engine = engine
        self.dialect = "postgresql" if engine.dialect.name == "postgresql" else "sqlite"
        processor = UTCDateTime().bind_processor(engine.dialect)
        self._stamp: Callable[[datetime], Any] = processor or (lambda value: value)
        self._lock = threading.Lock()
        self._raw: Any = None

    @contextmanager
    def transaction(self) -> Iterator[Cursor]:
        """Yield a cursor in a write transaction (SQLite: ``BEGIN IMMEDIATE``)."""
        with self._lock:
            if self._raw is None:
                self._raw = self._engine.raw_connection()
            driver = self._raw.driver_connection
            cursor = driver.cursor()
            try:
                if self.dialect == "sqlite":
                    cursor.execute("BEGIN IMMEDIATE")
                yield Cursor(cursor, self.dialect, self._stamp)
                driver.commit() if self.dialect == "postgresql" else cursor.execute("COMMIT")
            except BaseException:
                self._rollback(driver)
                raise
            finally:
                cursor.close()

    def _rollback(self, driver: Any) -> None:
        try:
            if self.dialect == "sqlite":
                if driver.in_transaction:
                    driver.execute("ROLLBACK")
            else:
                driver.rollback()
        except Exception:
            # A broken connection (e.g. the database restarted): take a fresh one next time.
            self._raw.invalidate()
            self._raw = None

    def close(self) -> None:
        with self._lock:
            if self._raw is not None:
                self._raw.close()
                self._raw = None
