"""Answers sent while the server is away: kept, sent again once it is back, stored once.

A real server process is SIGKILLed between the lease and the answer, then started again on the
same database (the lease lives there), as `leopard up` restarts a server that died.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from server.client import ServerUnavailable
from tests.daemon.support import server_rows, wait_for
from tests.support.server_process import ServerProcess
from tests.webui.support import make_queries, register_env
from webui.outbox import AnswerOutbox, PendingAnswer

pytestmark = pytest.mark.e2e

ENV = "leopard/CliffWalking-v0"


def answers_of(server: ServerProcess, query_id: int) -> list[tuple[str]]:
    return server_rows(server, "SELECT choice FROM answers WHERE query_id = ?", query_id)


def test_an_answer_sent_while_the_server_is_down_is_stored_once_it_is_back(
    server: ServerProcess, tmp_path: Path
) -> None:
    register_env(server.client("admin"), ENV)
    make_queries(server.client("trainer"), ENV, 2)
    labeller = server.client("labeller")
    lease = labeller.lease_query(env=ENV)
    assert lease is not None
    refused: list[Exception] = []
    outbox = AnswerOutbox(lambda: labeller, refused.append, retry_seconds=0.2)

    server.kill()
    with pytest.raises(ServerUnavailable):
        outbox.send(PendingAnswer(lease.query_id, "a", 2.5))
    assert outbox.pending == 1
    time.sleep(0.5)  # a few failed rounds while it is away
    assert outbox.pending == 1
    server.start()

    wait_for(lambda: outbox.pending == 0, timeout=30, what="the kept answer to be sent")
    assert answers_of(server, lease.query_id) == [("a",)]
    assert refused == []


def test_an_answer_stored_whose_reply_was_lost_is_not_stored_twice(
    server: ServerProcess, tmp_path: Path
) -> None:
    register_env(server.client("admin"), ENV)
    make_queries(server.client("trainer"), ENV, 1)
    labeller = server.client("labeller")
    lease = labeller.lease_query(env=ENV)
    assert lease is not None
    labeller.answer_query(lease.query_id, "b", 1.0)  # stored; pretend the reply never came
    refused: list[Exception] = []
    outbox = AnswerOutbox(lambda: labeller, refused.append, retry_seconds=0.2)

    server.kill()
    with pytest.raises(ServerUnavailable):
        outbox.send(PendingAnswer(lease.query_id, "b", 1.0))
    server.start()

    wait_for(lambda: outbox.pending == 0, timeout=30, what="the repeat to be settled")
    assert answers_of(server, lease.query_id) == [("b",)]
    assert refused == []  # "you already answered" means done, not an error to show
