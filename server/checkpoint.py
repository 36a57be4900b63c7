"""Background WAL checkpoints for SQLite, so no request pays for one.

By default SQLite checkpoints inside whichever commit pushes the WAL past 1000 pages: that
request then copies pages into the database file and syncs it, a stall of tens of
milliseconds on the event loop. The server turns automatic checkpoints off on its own
connections (`server.db`) and a daemon thread runs a PASSIVE checkpoint every interval instead;
PASSIVE never blocks readers or writers, and sqlite3 releases the GIL while it works.
"""

from __future__ import annotations

import sqlite3
import threading

from sqlalchemy.engine import make_url


class WalCheckpointer:
    """Runs ``PRAGMA wal_checkpoint(PASSIVE)`` on the SQLite file every ``interval`` seconds."""

    def __init__(self, url: str, *, interval: float = 1.0) -> None:
        database = make_url(url).database
        if not database or database == ":memory:":
            raise ValueError(f"checkpoints need a SQLite file, not {url!r}")
        self._path = database
        self._interval = interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="wal-checkpoint", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def _loop(self) -> None:
        connection = sqlite3.connect(self._path, timeout=10, check_same_thread=False)
        try:
            while not self._stop.wait(self._interval):
                connection.execute("PRAGMA wal_checkpoint(PASSIVE)")
        finally:
            connection.close()
