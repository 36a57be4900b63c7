"""Prepared SQL for the labelling hot path (token checks, lease and answer), without the ORM.

Each lease or answer is a tiny write transaction. Checking a connection out of SQLAlchemy's
pool, wrapping it in a Session and executing through the engine cost several times more CPU
than SQLite's own work (about 1 ms against 0.2 ms per label round trip), so these calls run
SQL text straight on DBAPI connections, through one async `Cursor` interface:

- SQLite: one long-lived sqlite3 connection (from the engine, so with its pragmas), used on the
  event loop. Its calls never suspend, so a transaction runs start to commit without another
  request interleaving, and no thread hop is paid.
- PostgreSQL: a pool of psycopg async connections, awaited on the event loop: a slow database
  delays the requests waiting for it and nothing else, and concurrent commits proceed in
  parallel (their disk flushes are shared). There every statement is a round trip to another
  process, which on a busy machine costs more than the statement itself, so a lease or an
  answer is one call of a server-side function (migration 0003) run through `HotPath.atomic`:
  no ``BEGIN`` and ``COMMIT`` round trips around it.
"""

from __future__ import annotations

import asyncio
import re
import threading
from collections.abc import AsyncIterator, Callable
from contextlib import AbstractAsyncContextManager, asynccontextmanager
from datetime import UTC, datetime
from typing import Any

import psycopg
from sqlalchemy import Engine
from sqlalchemy.engine import make_url

from server.models import UTCDateTime


class SQL:
    """One statement written with ``:name`` parameters, also spelt for psycopg (``%(name)s``)."""

    def __init__(self, sql: str) -> None:
        self.text = {"sqlite": sql, "postgresql": re.sub(r"(?<!:):(\w+)", r"%(\1)s", sql)}


class Refused(Exception):
    """A server-side function refused the call (SQLSTATE ``LP...``); the statement, and all it
    had done, was rolled back."""

    def __init__(self, sqlstate: str) -> None:
        super().__init__(f"refused with SQLSTATE {sqlstate}")
        self.sqlstate = sqlstate


class Cursor:
    """Runs `SQL` statements inside an open transaction (or alone, for `HotPath.lookup`)."""

    def __init__(self, cursor: Any, dialect: str, stamp: Callable[[datetime], Any]) -> None:
        self._cursor = cursor
        self.dialect = dialect
        self.stamp = stamp  # a datetime as this backend stores it (see models.UTCDateTime)

    async def run(self, statement: SQL, params: dict[str, Any]) -> int:
        """Execute; return the number of rows changed."""
        if self.dialect == "sqlite":
            return int(self._cursor.execute(statement.text["sqlite"], params).rowcount)
        await self._cursor.execute(statement.text["postgresql"], params)
        return int(self._cursor.rowcount)

    async def one(self, statement: SQL, params: dict[str, Any]) -> Any:
        """Execute; return the first row or None.

        Raises:
            Refused: a server-side function raised an ``LP...`` SQLSTATE.
        """
        if self.dialect == "sqlite":
            return self._cursor.execute(statement.text["sqlite"], params).fetchone()
        try:
            await self._cursor.execute(statement.text["postgresql"], params)
        except psycopg.Error as error:
            if error.sqlstate is not None and error.sqlstate.startswith("LP"):
                raise Refused(error.sqlstate) from None
            raise
        return await self._cursor.fetchone()

    async def all(self, statement: SQL, params: dict[str, Any]) -> list[Any]:
        if self.dialect == "sqlite":
            return list(self._cursor.execute(statement.text["sqlite"], params).fetchall())
        await self._cursor.execute(statement.text["postgresql"], params)
        return list(await self._cursor.fetchall())


class HotPath:
    """Short transactions of prepared SQL on the engine's database (see the module docstring)."""

    def __init__(self, engine: Engine, *, pool_size: int = 8) -> None:
        self.dialect = "postgresql" if engine.dialect.name == "postgresql" else "sqlite"
        processor = UTCDateTime().bind_processor(engine.dialect)
        self._stamp: Callable[[datetime], Any] = processor or (lambda value: value)
        self._engine = engine
        self._lock = threading.Lock()
        self._raw: Any = None  # the SQLite connection
        self._pool = _AsyncPool(engine, pool_size) if self.dialect == "postgresql" else None

    @asynccontextmanager
    async def transaction(self) -> AsyncIterator[Cursor]:
        """Yield a cursor in a write transaction (SQLite: ``BEGIN IMMEDIATE``) that commits at
        the end of the block, or rolls back on an exception."""
        if self._pool is not None:
            async with (
                self._pool.connection() as connection,
                connection.transaction(),
                connection.cursor() as cursor,
            ):
                yield Cursor(cursor, self.dialect, self._stamp)
            return
        with self._lock:
            driver = self._sqlite()
            cursor = driver.cursor()
            try:
                cursor.execute("BEGIN IMMEDIATE")
                yield Cursor(cursor, self.dialect, self._stamp)
                cursor.execute("COMMIT")
            except BaseException:
                self._rollback(driver)
                raise
            finally:
                cursor.close()

    def atomic(self) -> AbstractAsyncContextManager[Cursor]:
        """A cursor for one lease or answer: on SQLite, `transaction` itself (not wrapped in
        another context manager: this runs on every call); on PostgreSQL, outside any
        transaction block, because there the work is a single statement (a server-side
        function), which is a transaction by itself."""
        return self.transaction() if self._pool is None else self._statement(self._pool)

    @asynccontextmanager
    async def _statement(self, pool: _AsyncPool) -> AsyncIterator[Cursor]:
        async with pool.connection() as connection, connection.cursor() as cursor:
            yield Cursor(cursor, self.dialect, self._stamp)

    async def lookup(self, statement: SQL, params: dict[str, Any]) -> Any:
        """One read statement outside any transaction; its first row or None."""
        if self._pool is not None:
            async with self._pool.connection() as connection, connection.cursor() as cursor:
                return await Cursor(cursor, self.dialect, self._stamp).one(statement, params)
        with self._lock:
            cursor = self._sqlite().cursor()
            try:
                return cursor.execute(statement.text["sqlite"], params).fetchone()
            finally:
                cursor.close()

    def stamp(self, value: datetime) -> Any:
        """A datetime as this backend stores it."""
        return self._stamp(value)

    def parse_time(self, value: Any) -> datetime | None:
        """A stored datetime read back, timezone-aware UTC (raw SQLite gives its text)."""
        if value is None:
            return None
        if isinstance(value, str):
            value = datetime.fromisoformat(value)
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)

    def _sqlite(self) -> Any:
        if self._raw is None:
            self._raw = self._engine.raw_connection()
        return self._raw.driver_connection

    def _rollback(self, driver: Any) -> None:
        try:
            if driver.in_transaction:
                driver.execute("ROLLBACK")
        except Exception:
            # A broken connection (e.g. the file went away): take a fresh one next time.
            self._raw.invalidate()
            self._raw = None

    async def close(self) -> None:
        if self._pool is not None:
            await self._pool.close()
        with self._lock:
            if self._raw is not None:
                self._raw.close()
                self._raw = None


class _AsyncPool:
    """At most ``size`` psycopg async connections (autocommit; transactions are explicit)."""

    def __init__(self, engine: Engine, size: int) -> None:
        url = make_url(engine.url).set(drivername="postgresql")
        self._conninfo = url.render_as_string(hide_password=False)
        self._size = size
        self._idle: list[psycopg.AsyncConnection[Any]] = []
        self._slots: asyncio.Semaphore | None = None

    @asynccontextmanager
    async def connection(self) -> AsyncIterator[psycopg.AsyncConnection[Any]]:
        if self._slots is None:
            self._slots = asyncio.Semaphore(self._size)
        async with self._slots:
            connection = self._idle.pop() if self._idle else await self._connect()
            try:
                yield connection
            except psycopg.OperationalError:
                await connection.close()  # broken (e.g. the server restarted): never reuse
                raise
            finally:
                if connection.info.transaction_status == psycopg.pq.TransactionStatus.IDLE:
                    self._idle.append(connection)
                elif not connection.closed:
                    await connection.close()  # e.g. cancelled mid-statement

    async def _connect(self) -> psycopg.AsyncConnection[Any]:
        return await psycopg.AsyncConnection.connect(self._conninfo, autocommit=True)

    async def close(self) -> None:
        while self._idle:
            await self._idle.pop().close()
