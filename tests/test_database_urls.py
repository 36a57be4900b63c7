"""A database URL that cannot work costs one line and exit 2, for every command that takes one
(`leopard server`, `leopard db upgrade`, `leopard token ...`), not a traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest

from tests.support.server_process import free_port

CASES = [
    ("nosuchdialect://x/y", "database backend 'nosuchdialect'"),
    ("postgresql+nosuchdriver://u@h/db", "driver 'postgresql+nosuchdriver'"),
    ("not a url", "is not a database URL"),
    (f"postgresql+psycopg://u:secret@127.0.0.1:{free_port()}/db", "Connection refused"),
]
COMMANDS = [["server", "--port", str(free_port())], ["db", "upgrade"], ["token", "list"]]


@pytest.mark.parametrize(("url", "expected"), CASES)
@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c[:2]))
def test_a_bad_database_url_is_one_line_and_exit_2(
    command: list[str], url: str, expected: str
) -> None:
    argv = [sys.executable, "-m", "leopard.cli", *command, "--db", url]
    result = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [result.stderr.strip()]
    assert expected in result.stderr
    assert "secret" not in result.stderr  # the password is not shown
