"""A fresh real server per browser test: the labeller leases from every env on it."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.support.server_process import ServerProcess, running_server, temporary_database


@pytest.fixture
def server(tmp_path: Path) -> Iterator[ServerProcess]:
    with (
        temporary_database(tmp_path) as url,
        running_server(url, log_path=tmp_path / "server.log") as process,
    ):
        yield process
