"""Shared fixtures: a migrated database per backend and a real server process on it."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.server_process import (
    ServerProcess,
    database_kinds,
    running_server,
    temporary_database,
)


@pytest.fixture(params=database_kinds())
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """A fresh migrated database: SQLite, and PostgreSQL if LEOPARD_TEST_DATABASE_URL is set."""
    with temporary_database(tmp_path, kind=request.param) as url:
        yield url


@pytest.fixture(scope="module", params=database_kinds())
def leopard_server(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[ServerProcess]:
    """One real ``leopard server`` per test module and backend; tests use their own env names."""
    directory = tmp_path_factory.mktemp("leopard-server")
    with (
        temporary_database(directory, kind=request.param) as url,
        running_server(url, log_path=directory / "server.log") as server,
    ):
        yield server
