"""`leopard ui` refusing bad input as a real process: one line on stderr, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest


def test_a_cache_directory_that_cannot_be_made_is_one_line_and_exit_2(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    command = [sys.executable, "-m", "leopard.cli", "ui", "--server", "http://127.0.0.1:9"]
    result = subprocess.run(
        [*command, "--port", "8089", "--cache-dir", str(blocker / "cache")],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip() == (
        f"leopard ui: error: --cache-dir {blocker / 'cache'} cannot be used as a directory "
        "(Not a directory)"
    )


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--server", "notaurl"], "server_url must start with http:// or https://: notaurl"),
        (["--port", "99999"], "port must lie in 1..65535, got 99999"),
    ],
)
def test_a_bad_server_url_or_port_is_one_line_and_exit_2(flags: list[str], expected: str) -> None:
    command = [sys.executable, "-m", "leopard.cli", "ui", "--server", "http://127.0.0.1:9"]
    result = subprocess.run(
        [*command, *flags], capture_output=True, text=True, timeout=120, check=False
    )
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip() == f"leopard ui: error: {expected}"
