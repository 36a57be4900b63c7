"""The labelling calls' fast lane (`server.routers.labelling.FastLane`) answers as FastAPI's
own route does: the same answer request is sent both ways (an id written with a leading zero
is left to FastAPI's router, which reads it as the same id) and must get the same reply."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from tests.server.helpers import must, new_env, trajectory
from tests.support.server_process import ServerProcess, table_counts

JSON_LIMIT = 1024


@pytest.fixture(scope="module")
def server_environment() -> dict[str, str]:
    return {"LEOPARD_MAX_JSON_BYTES": str(JSON_LIMIT)}


def _queries(server: ServerProcess, count: int) -> tuple[str, list[int]]:
    trainer = server.client("trainer")
    env = new_env(trainer)
    stored = trainer.upload_trajectory(env, trajectory(20))
    return env, [
        trainer.create_query(env, (stored.id, i, 8), (stored.id, 10, 8)).id for i in range(count)
    ]


def _answer(
    server: ServerProcess, token: str, path_id: str, body: bytes | Iterator[bytes]
) -> httpx.Response:
    headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/json"}
    url = f"{server.url}/api/v1/queries/{path_id}/answer"
    return httpx.post(url, content=body, headers=headers)


def _both_ways(
    server: ServerProcess, token: str, query_id: int, body: bytes
) -> tuple[httpx.Response, httpx.Response]:
    """The reply through the fast lane, then through FastAPI's router; nothing stored."""
    before = table_counts(server.db_url)
    replies = (
        _answer(server, token, str(query_id), body),
        _answer(server, token, f"0{query_id}", body),
    )
    assert table_counts(server.db_url) == before
    return replies


@pytest.mark.parametrize(
    ("body", "status"),
    [
        (b'{"choice": "a", "seconds": 1.0}', 409),  # no lease held
        (b'{"choice": "maybe", "seconds": 1.0}', 422),
        (b'{"choice": "a", "seconds": 1.0, "lease_next": 3}', 422),
        (b'{"choice": "a"', 400),
        (b"\xff\xfe not json", 400),
    ],
)
def test_refusals_are_the_same_both_ways(
    leopard_server: ServerProcess, body: bytes, status: int
) -> None:
    _env, (query_id,) = _queries(leopard_server, 1)
    fast, routed = _both_ways(leopard_server, leopard_server.token("labeller"), query_id, body)
    assert fast.status_code == routed.status_code == status, (fast.text, routed.text)
    assert fast.json() == routed.json()
    assert fast.headers["content-type"] == routed.headers["content-type"]


def test_unknown_query_and_wrong_role_are_the_same_both_ways(
    leopard_server: ServerProcess,
) -> None:
    body = b'{"choice": "a", "seconds": 1.0}'
    labeller, trainer = leopard_server.token("labeller"), leopard_server.token("trainer")
    for token, query_id, status in [(labeller, 987_654, 404), (trainer, 1, 403)]:
        fast, routed = _both_ways(leopard_server, token, query_id, body)
        assert fast.status_code == routed.status_code == status, (fast.text, routed.text)
        assert fast.json() == routed.json()


def test_a_chunked_body_over_the_limit_is_the_same_413_both_ways(
    leopard_server: ServerProcess,
) -> None:
    _env, (query_id,) = _queries(leopard_server, 1)
    token = leopard_server.token("labeller")
    replies = [
        _answer(leopard_server, token, path_id, iter([b" " * 600] * 3))  # 1800 bytes, chunked
        for path_id in (str(query_id), f"0{query_id}")
    ]
    assert [reply.status_code for reply in replies] == [413, 413]
    assert replies[0].json() == replies[1].json()
    assert str(JSON_LIMIT) in replies[0].json()["detail"]


def test_answers_are_the_same_both_ways(leopard_server: ServerProcess) -> None:
    env, queries = _queries(leopard_server, 3)
    token = leopard_server.token("labeller")
    labeller = leopard_server.client(token)
    body = b'{"choice": "b", "seconds": 2.5, "lease_next": true}'
    first = must(labeller.lease_query(env)).query_id
    fast = _answer(leopard_server, token, str(first), body)
    assert fast.status_code == 201, fast.text
    second = fast.json()["next"]["query_id"]
    routed = _answer(leopard_server, token, f"0{second}", body)
    assert routed.status_code == 201, routed.text
    replies = [fast.json(), routed.json()]
    assert [first, second, replies[1]["next"]["query_id"]] == queries  # oldest first
    for reply in replies:  # what differs between the two answers (ids, times) set aside
        for changing in ("id", "query_id", "created_at"):
            reply.pop(changing)
        for changing in ("query_id", "expires_at", "fragment_a"):
            reply["next"].pop(changing)
    assert replies[0] == replies[1]
    history = {answer.query_id: answer.choice for answer in labeller.list_answers(env=env)}
    assert history == {first: "b", second: "b"}
