"""SIGKILL in the middle of uploads: every acknowledged upload survives, the file is intact."""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

from sqlalchemy.engine import make_url

from server.client import LeopardAPIError, ServerUnavailable
from tests.server.helpers import new_env, trajectory
from tests.support.server_process import ServerProcess, create_token, temporary_database

UPLOADERS = 4


def _upload_until_refused(
    server: ServerProcess, env: str, worker: int, acknowledged: list[tuple[str, int, str]]
) -> None:
    client = server.client("trainer", timeout=5.0)
    labeller = server.client("labeller", timeout=5.0)
    for index in range(100_000):
        key = f"w{worker}-{index}"
        try:
            if index % 3 == 2:
                demo = labeller.upload_demonstration(env, "positive", trajectory(30, seed=index))
                acknowledged.append(("demonstration", demo.id, demo.sha256))
            else:
                arrays = trajectory(30, seed=index)
                stored = client.upload_trajectory(env, arrays, idempotency_key=key)
                acknowledged.append(("trajectory", stored.id, stored.sha256))
        except (ServerUnavailable, LeopardAPIError):
            return


def test_uploads_acknowledged_before_sigkill_survive_it(tmp_path: Path) -> None:
    with temporary_database(tmp_path) as url:
        server = ServerProcess(url)
        server.tokens = {
            role: create_token(url, role=role, name=f"durable-{role}")
            for role in ("trainer", "labeller")
        }
        server.start()
        env = new_env(server.client("trainer"))
        acknowledged: list[tuple[str, int, str]] = []
        workers = [
            threading.Thread(target=_upload_until_refused, args=(server, env, i, acknowledged))
            for i in range(UPLOADERS)
        ]
        for worker in workers:
            worker.start()
        while len(acknowledged) < 40:
            time.sleep(0.01)
        server.kill()
        for worker in workers:
            worker.join(timeout=30)
        assert len(acknowledged) >= 40

        database = make_url(url).database
        assert database is not None
        with sqlite3.connect(database) as connection:
            assert connection.execute("PRAGMA integrity_check").fetchone() == ("ok",)
        server.start()
        try:
            trainer = server.client("trainer")
            labeller = server.client("labeller")
            for kind, row_id, sha256 in acknowledged:
                if kind == "trajectory":
                    assert trainer.get_trajectory(row_id).sha256 == sha256
                else:
                    assert labeller.get_demonstration(row_id).sha256 == sha256
        finally:
            server.stop()
