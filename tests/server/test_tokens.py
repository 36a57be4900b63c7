"""Token life cycle against real servers: listed without secrets, revoked (over the API or the
CLI) and expired tokens fail on the very next request, in every worker process."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from datetime import timedelta
from pathlib import Path

import httpx
import pytest
from sqlalchemy import text, update

from server.db import Database
from server.models import Token, utcnow
from tests.server.helpers import new_env, trajectory
from tests.support.server_process import (
    ServerProcess,
    database_kinds,
    running_server,
    temporary_database,
)

REQUESTS_AFTER = 20  # enough to reach every worker process more than once


@pytest.fixture(scope="module", params=database_kinds())
def two_worker_server(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[ServerProcess]:
    """``leopard server --workers 2``: requests land on either process."""
    directory = tmp_path_factory.mktemp("two-workers")
    with (
        temporary_database(directory, kind=request.param) as url,
        running_server(url, log_path=directory / "server.log", workers=2) as server,
    ):
        yield server


def _status(server: ServerProcess, token: str) -> int:
    headers = {"Authorization": f"Bearer {token}"}
    return httpx.get(f"{server.url}/api/v1/whoami", headers=headers).status_code


def _warm(server: ServerProcess, token: str) -> None:
    """Use ``token`` on every worker (any auth cache would now hold it)."""
    assert [_status(server, token) for _ in range(REQUESTS_AFTER)] == [200] * REQUESTS_AFTER


def test_a_token_revoked_over_the_api_fails_on_the_very_next_request(
    two_worker_server: ServerProcess,
) -> None:
    admin = two_worker_server.client("admin")
    created = admin.create_token("revoked-over-api", "labeller")
    _warm(two_worker_server, created.token)
    revoked = admin.revoke_tokens(created.prefix or "")
    assert [token.id for token in revoked] == [created.id] and not revoked[0].active
    statuses = [_status(two_worker_server, created.token) for _ in range(REQUESTS_AFTER)]
    assert statuses == [401] * REQUESTS_AFTER
    response = httpx.get(
        f"{two_worker_server.url}/api/v1/whoami",
        headers={"Authorization": f"Bearer {created.token}"},
    )
    assert "revoked" in response.json()["detail"]


def test_a_token_revoked_while_labelling_fails_on_the_next_lease_and_answer(
    two_worker_server: ServerProcess,
) -> None:
    """On PostgreSQL a lease or answer checks a token its process has seen valid inside its
    own statement, not at the gate: a revocation still ends it on the next call, with
    nothing leased or answered."""
    trainer = two_worker_server.client("trainer")
    env = new_env(trainer)
    stored = trainer.upload_trajectory(env, trajectory(40))
    for start in range(REQUESTS_AFTER + 1):
        trainer.create_query(env, (stored.id, start, 8), (stored.id, start + 1, 8))
    admin = two_worker_server.client("admin")
    created = admin.create_token("revoked-while-labelling", "labeller")
    headers = {"Authorization": f"Bearer {created.token}"}

    def call(path: str, body: dict[str, object]) -> httpx.Response:
        # A new connection each time, so the calls reach every worker process.
        return httpx.post(f"{two_worker_server.url}/api/v1{path}", json=body, headers=headers)

    lease = call("/queries/lease", {"env": env}).json()
    answer: dict[str, object] = {"choice": "a", "seconds": 1.0, "lease_next": True}
    for _ in range(REQUESTS_AFTER - 1):
        assert call("/queries/lease", {"env": env}).json()["query_id"] == lease["query_id"]
        lease = call(f"/queries/{lease['query_id']}/answer", answer).json()["next"]
    admin.revoke_tokens(created.prefix or "")
    calls: list[tuple[str, dict[str, object]]] = [
        ("/queries/lease", {"env": env}),
        (f"/queries/{lease['query_id']}/answer", answer),
    ]
    for path, body in calls * 4:
        response = call(path, body)
        assert response.status_code == 401, response.text
        assert "revoked" in response.json()["detail"]
    answered = trainer.feedback(env, limit=1000).items
    assert len(answered) == REQUESTS_AFTER - 1
    held = labeller_leases(two_worker_server.db_url, "revoked-while-labelling")
    assert held == [lease["query_id"]]  # the lease held at the revocation, nothing new


def labeller_leases(db_url: str, name: str) -> list[int]:
    database = Database(db_url)
    try:
        with database.reader() as session:
            rows = session.execute(
                text(
                    "SELECT l.query_id FROM leases l JOIN labellers b ON b.id = l.labeller_id "
                    "WHERE b.name = :name"
                ),
                {"name": name},
            )
            return [row[0] for row in rows]
    finally:
        database.dispose()


def test_leopard_token_revoke_by_name_ends_every_token_of_that_labeller(
    two_worker_server: ServerProcess,
) -> None:
    tokens = [two_worker_server.token("labeller", "revoked-by-cli") for _ in range(2)]
    keeper = two_worker_server.token("labeller", "keeps-working")
    for token in (*tokens, keeper):
        _warm(two_worker_server, token)
    command = [sys.executable, "-m", "leopard.cli", "token", "revoke", "revoked-by-cli"]
    done = subprocess.run(
        [*command, "--db", two_worker_server.db_url], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("revoked ") == 2
    for token in tokens:
        assert _status(two_worker_server, token) == 401
    assert _status(two_worker_server, keeper) == 200
    listed = subprocess.run(
        [sys.executable, "-m", "leopard.cli", "token", "list", "--db", two_worker_server.db_url],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    rows = [line for line in listed.splitlines() if "revoked-by-cli" in line]
    assert len(rows) == 2 and all(row.rstrip().endswith("revoked") for row in rows)
    assert not any(token in listed for token in tokens)  # never the secrets


def test_an_expired_token_fails_on_the_next_request(two_worker_server: ServerProcess) -> None:
    admin = two_worker_server.client("admin")
    created = admin.create_token("expiring", "trainer", expires_at=utcnow() + timedelta(days=1))
    _warm(two_worker_server, created.token)
    database = Database(two_worker_server.db_url)
    try:
        with database.transaction() as session:
            moved = update(Token).where(Token.id == created.id)
            session.execute(moved.values(expires_at=utcnow() - timedelta(seconds=1)))
    finally:
        database.dispose()
    assert _status(two_worker_server, created.token) == 401
    listed = {token.id: token for token in admin.list_tokens()}
    assert not listed[created.id].active and listed[created.id].revoked_at is None


def test_revoking_an_unknown_target_is_a_404_naming_it(two_worker_server: ServerProcess) -> None:
    response = httpx.post(
        f"{two_worker_server.url}/api/v1/tokens/revoke",
        json={"target": "nobody-at-all"},
        headers={"Authorization": f"Bearer {two_worker_server.tokens['admin']}"},
    )
    assert response.status_code == 404 and "nobody-at-all" in response.json()["detail"]


def test_only_admins_manage_tokens(two_worker_server: ServerProcess, tmp_path: Path) -> None:
    for role in ("labeller", "trainer"):
        headers = {"Authorization": f"Bearer {two_worker_server.tokens[role]}"}
        response = httpx.get(f"{two_worker_server.url}/api/v1/tokens", headers=headers)
        assert response.status_code == 403
