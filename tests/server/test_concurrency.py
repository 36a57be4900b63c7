"""Labellers leasing and answering at once against real servers: eight on one SQLite file, and
four on a server of two worker processes on each backend."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from sqlalchemy import text

from server.db import WRITE_OPTION, Database
from tests.server.helpers import must, new_env, trajectory
from tests.support.server_process import (
    ServerProcess,
    database_kinds,
    running_server,
    temporary_database,
)

LABELLERS = 8
QUERIES = 200


def _label_until_done(server: ServerProcess, env: str, token: str) -> list[int]:
    answered = []
    with server.client(token, timeout=30.0) as labeller:
        while (lease := labeller.lease_query(env)) is not None:
            labeller.answer_query(lease.query_id, "a", seconds=0.5)
            answered.append(lease.query_id)
    return answered


def test_eight_labellers_each_answer_every_query_exactly_once(
    server: ServerProcess,
) -> None:
    _check_exactly_once(server, LABELLERS, QUERIES)


@pytest.mark.parametrize("kind", database_kinds())
def test_across_worker_processes_each_query_is_answered_exactly_once(
    kind: str, tmp_path: Path
) -> None:
    with (
        temporary_database(tmp_path, kind=kind) as url,
        running_server(url, log_path=tmp_path / "server.log", workers=2) as server,
    ):
        _check_exactly_once(server, labellers=4, queries=60)


def _check_exactly_once(server: ServerProcess, labellers: int, queries: int) -> None:
    """``labellers`` at once answer each of ``queries`` queries (each wanting them all) once."""
    trainer = server.client("trainer")
    env = new_env(trainer)
    stored = trainer.upload_trajectory(env, trajectory(40))
    for index in range(queries):
        start = index % 32
        trainer.create_query(
            env,
            (stored.id, start, 8),
            (stored.id, 32, 8),
            priority=index % 7,
            answers_wanted=labellers,
        )
    tokens = [server.token("labeller") for _ in range(labellers)]
    with ThreadPoolExecutor(labellers) as pool:
        results = list(pool.map(lambda t: _label_until_done(server, env, t), tokens))

    # Any 5xx or 409 would have raised inside a worker and failed the map above.
    for answered in results:
        assert len(answered) == queries and len(set(answered)) == queries
    database = Database(server.db_url)
    with database.engine.connect() as connection:
        rows = connection.execute(
            text(
                "SELECT q.id, q.answers_count, q.is_open, count(a.id), "
                "count(DISTINCT a.labeller_id) FROM queries q "
                "JOIN envs e ON e.id = q.env_id LEFT JOIN answers a ON a.query_id = q.id "
                "WHERE e.name = :env GROUP BY q.id, q.answers_count, q.is_open"
            ),
            {"env": env},
        ).all()
    database.dispose()
    assert len(rows) == queries
    for _query, counted, is_open, stored_answers, distinct in rows:
        assert counted == stored_answers == distinct == labellers
        assert not is_open
    feed = trainer.feedback(env, limit=1000)
    more = trainer.feedback(env, after=feed.next_cursor, limit=1000)
    answer_ids = [must(item.preference).answer_id for item in feed.items + more.items]
    assert len(answer_ids) == len(set(answer_ids)) == labellers * queries


def test_a_lease_waits_for_a_query_locked_by_another_leaser_instead_of_finding_nothing(
    leopard_server: ServerProcess,
) -> None:
    """A query that wants two answers, row-locked by a transaction leasing it (here, one held
    open by the test): the second labeller's lease waits for it and gets the query, rather
    than hearing "nothing to label" while the query still has room."""
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    stored = trainer.upload_trajectory(env, trajectory(20))
    query = trainer.create_query(env, (stored.id, 0, 8), (stored.id, 8, 8), answers_wanted=2)
    labeller = leopard_server.client(leopard_server.token("labeller"), timeout=60.0)
    database = Database(leopard_server.db_url)
    leases: list[object] = []
    try:
        writer = database.engine.execution_options(**{WRITE_OPTION: True})
        with writer.connect() as blocker:
            # SQLite: BEGIN IMMEDIATE (the write option) locks the whole file for writers.
            lock = "" if database.is_sqlite else " FOR UPDATE"
            blocker.execute(text("SELECT id FROM queries WHERE id = :id" + lock), {"id": query.id})
            leasing = threading.Thread(target=lambda: leases.append(labeller.lease_query(env)))
            leasing.start()
            leasing.join(timeout=2.0)
            assert leasing.is_alive(), f"answered while the query was locked: {leases}"
            blocker.rollback()
        leasing.join(timeout=60.0)
    finally:
        database.dispose()
    assert [must(lease).query_id for lease in leases] == [query.id]  # type: ignore[attr-defined]
