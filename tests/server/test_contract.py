"""The served OpenAPI document says what the server does: its limits, its statuses, its
methods; names that could climb out of a path are refused; NUL is refused on every backend."""

from __future__ import annotations

from typing import Any

import httpx
import pytest

from tests.server.helpers import new_env, trajectory
from tests.support.server_process import ServerProcess, table_counts


def _spec(server: ServerProcess) -> dict[str, Any]:
    return httpx.get(f"{server.url}/openapi.json").json()


def _schema(spec: dict[str, Any], node: dict[str, Any]) -> dict[str, Any]:
    while "$ref" in node:
        node = spec["components"]["schemas"][node["$ref"].rsplit("/", 1)[-1]]
    return node


def _body(spec: dict[str, Any], path: str, method: str = "post") -> dict[str, Any]:
    content = spec["paths"][path][method]["requestBody"]["content"]
    return _schema(spec, next(iter(content.values()))["schema"])


def _parameter(spec: dict[str, Any], path: str, name: str) -> dict[str, Any]:
    parameters = spec["paths"][path]["get"]["parameters"]
    return next(p["schema"] for p in parameters if p["name"] == name)


def _headers(server: ServerProcess, role: str = "admin") -> dict[str, str]:
    return {"Authorization": f"Bearer {server.tokens[role]}"}


def test_openapi_declares_the_limits_the_server_enforces(leopard_server: ServerProcess) -> None:
    spec = _spec(leopard_server)
    for path in ("/api/v1/feedback", "/api/v1/queries", "/api/v1/answers"):
        assert _parameter(spec, path, "limit")["maximum"] == 1000
    seconds = _body(spec, "/api/v1/queries/lease")["properties"]["seconds"]["anyOf"][0]
    assert seconds["maximum"] == 3600
    tiers = _body(spec, "/api/v1/envs/{env}/rankings/{polarity}", "put")["properties"]["tiers"]
    assert tiers["items"]["minItems"] == 1
    assert "must differ" in _schema(spec, {"$ref": "QueryCreate"})["description"]
    query = spec["paths"]["/api/v1/queries"]["post"]["responses"]
    assert {"200", "201", "400", "422"} <= set(query)  # a repeat, a new one, bad JSON, bad input
    headers = _headers(leopard_server)
    over = httpx.get(f"{leopard_server.url}/api/v1/feedback?env=x&limit=1001", headers=headers)
    assert over.status_code == 422 and "limit" in over.json()["detail"]
    lease = httpx.post(
        f"{leopard_server.url}/api/v1/queries/lease", json={"seconds": 3601}, headers=headers
    )
    assert lease.status_code == 422 and "seconds" in lease.json()["detail"]


def test_identical_fragments_and_empty_tiers_are_refused(leopard_server: ServerProcess) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    stored = trainer.upload_trajectory(env, trajectory(20))
    fragment = {"trajectory_id": stored.id, "start": 0, "length": 8}
    before = table_counts(leopard_server.db_url)
    same = httpx.post(
        f"{leopard_server.url}/api/v1/queries",
        json={"env": env, "fragment_a": fragment, "fragment_b": fragment},
        headers=_headers(leopard_server, "trainer"),
    )
    assert same.status_code == 422 and "same fragment" in same.json()["detail"]
    empty = httpx.put(
        f"{leopard_server.url}/api/v1/envs/{env}/rankings/positive",
        json={"tiers": [[]]},
        headers=_headers(leopard_server, "labeller"),
    )
    assert empty.status_code == 422 and "tiers" in empty.json()["detail"]
    assert table_counts(leopard_server.db_url) == before


def test_undecodable_bodies_are_400_and_booleans_are_not_numbers(
    leopard_server: ServerProcess,
) -> None:
    url = f"{leopard_server.url}/api/v1/queries/lease"
    headers = _headers(leopard_server, "labeller") | {"Content-Type": "application/json"}
    broken = httpx.post(url, content=b'{"seconds": ', headers=headers)
    assert broken.status_code == 400 and "not valid JSON" in broken.json()["detail"]
    flag = httpx.post(url, json={"seconds": True}, headers=headers)
    assert flag.status_code == 422 and "not true or false" in flag.json()["detail"]


def test_a_repeated_idempotent_request_is_200_with_the_stored_result(
    leopard_server: ServerProcess,
) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    stored = trainer.upload_trajectory(env, trajectory(20))
    body = {
        "env": env,
        "fragment_a": {"trajectory_id": stored.id, "start": 0, "length": 8},
        "fragment_b": {"trajectory_id": stored.id, "start": 8, "length": 8},
        "idempotency_key": f"repeat-{env}",
    }
    url, headers = f"{leopard_server.url}/api/v1/queries", _headers(leopard_server, "trainer")
    first, again = (httpx.post(url, json=body, headers=headers) for _ in range(2))
    assert (first.status_code, again.status_code) == (201, 200)
    assert again.json()["id"] == first.json()["id"]


@pytest.mark.parametrize(
    ("method", "path", "allowed"),
    [
        ("GET", "/api/v1/queries/lease", "POST"),
        ("DELETE", "/api/v1/health", "GET"),
        ("POST", "/api/v1/envs/leopard/CliffWalking-v0", "GET, PATCH"),
        ("POST", "/api/v1/demonstrations/7", "DELETE, GET"),
        ("DELETE", "/api/v1/runs/some-run", "GET, PUT"),
    ],
)
def test_a_wrong_method_is_405_listing_every_allowed_one(
    leopard_server: ServerProcess, method: str, path: str, allowed: str
) -> None:
    response = httpx.request(method, leopard_server.url + path, headers=_headers(leopard_server))
    assert response.status_code == 405
    assert response.headers["allow"] == allowed
    assert allowed in response.json()["detail"]


@pytest.mark.parametrize(
    "path",
    [
        "/api/v1/envs/..%2F..%2Fetc%2Fpasswd",
        "/api/v1/envs/leopard/%2E%2E",
        "/api/v1/envs/%2E/rankings/positive",
    ],
)
def test_names_with_dot_segments_never_reach_a_route(
    leopard_server: ServerProcess, path: str
) -> None:
    response = httpx.get(leopard_server.url + path, headers=_headers(leopard_server))
    assert response.status_code == 404
    assert "no API endpoint" in response.json()["detail"]


@pytest.mark.parametrize("name", ["../escape", "a/../b", "..", "a/b/c"])
def test_env_and_run_names_that_climb_are_refused(leopard_server: ServerProcess, name: str) -> None:
    headers = _headers(leopard_server)
    created = httpx.post(
        f"{leopard_server.url}/api/v1/envs",
        json={
            "name": name,
            "observation_space": {"kind": "box", "shape": [3]},
            "action_space": {"kind": "discrete", "n": 4},
            "horizon": 10,
            "fragment_length": 4,
        },
        headers=headers,
    )
    assert created.status_code == 422 and "name" in created.json()["detail"]
    listed = httpx.get(
        f"{leopard_server.url}/api/v1/queries", params={"env": "x", "run": name}, headers=headers
    )
    assert listed.status_code == 422 and "run" in listed.json()["detail"]


def test_nul_is_refused_alike_on_every_backend(leopard_server: ServerProcess) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    url, headers = leopard_server.url, _headers(leopard_server)
    before = table_counts(leopard_server.db_url)
    replies = [
        httpx.put(f"{url}/api/v1/runs/r1", json={"env": env, "phase": "a\x00b"}, headers=headers),
        httpx.post(
            f"{url}/api/v1/tokens", json={"name": "a\x00b", "role": "labeller"}, headers=headers
        ),
        httpx.get(f"{url}/api/v1/answers", params={"labeller": "a\x00b"}, headers=headers),
        httpx.patch(f"{url}/api/v1/envs/{env}", json={"task": "x\x00"}, headers=headers),
        httpx.post(
            f"{url}/api/v1/demonstrations",
            data={"env": env, "polarity": "positive", "note": "a\x00b"},
            files={"file": ("d.npz", b"PK", "application/octet-stream")},
            headers=headers,
        ),
    ]
    for reply in replies:
        assert reply.status_code == 422, reply.text
    assert table_counts(leopard_server.db_url) == before
