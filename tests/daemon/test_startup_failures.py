"""`leopard trainer` refusing to start, as a real process: one line on stderr, exit 2, and no
request sent before every local check passed.

The "server" of most cases is a bare listening socket: whether the trainer connected to it is
then a fact the test can read (a pending connection), not a guess from timing.
"""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.daemon.support import ENV, TINY, Daemons, trainer_command, wait_for_phase
from tests.support.server_process import ServerProcess, free_port
from trainer.daemon.runlock import lock_run_directory

pytestmark = pytest.mark.e2e


@pytest.fixture
def listener() -> Iterator[socket.socket]:
    """A socket that accepts connections into its backlog and never answers."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(8)
        sock.setblocking(False)
        yield sock


def url_of(sock: socket.socket) -> str:
    return f"http://127.0.0.1:{sock.getsockname()[1]}"


def was_contacted(sock: socket.socket) -> bool:
    try:
        connection, _ = sock.accept()
    except BlockingIOError:
        return False
    connection.close()
    return True


def refuse(command: list[str]) -> str:
    """Run a trainer that must refuse to start; its one stderr line."""
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("leopard trainer: error: ")
    return lines[0]


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--wait-min-answers", "-1"], "command line: wait.min_answers"),
        (["--iterations", "0"], "command line: iterations"),
        (["--fragment-length", "100000"], "exceeds the horizon"),
        (["--rollout-steps", "10"], "fewer than one episode"),
    ],
)
def test_bad_flags_are_named_as_flags_before_any_request(
    listener: socket.socket, tmp_path: Path, flags: list[str], expected: str
) -> None:
    line = refuse(trainer_command(url_of(listener), "some-token", tmp_path, *flags))
    assert expected in line
    assert not was_contacted(listener)


def test_a_replay_buffer_too_big_for_the_machine_is_refused_before_any_request(
    listener: socket.socket, tmp_path: Path
) -> None:
    """CarRacing's pixels in SAC's replay buffer: ten million transitions need about 550 GB.
    Setting a smaller buffer_size under [agent] passes the check (start-up then goes on to
    reach the server, here one that never answers)."""
    huge, small = tmp_path / "huge.toml", tmp_path / "small.toml"
    huge.write_text("[agent]\nbuffer_size = 10000000\n")
    small.write_text("[agent]\nbuffer_size = 1000\n")
    car = ["--env", "CarRacing-v3", "--wait-server-seconds", "1"]
    line = refuse(trainer_command(url_of(listener), "token", tmp_path, *car, "--config", str(huge)))
    assert "SAC's replay buffer of buffer_size 10000000" in line
    assert "set a smaller buffer_size under [agent]" in line
    assert not was_contacted(listener)

    nobody = f"http://127.0.0.1:{free_port()}"
    line = refuse(trainer_command(nobody, "token", tmp_path, *car, "--config", str(small)))
    assert "no server answers" in line


def test_a_data_directory_that_cannot_be_written_is_refused_before_any_request(
    listener: socket.socket, tmp_path: Path
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    line = refuse(trainer_command(url_of(listener), "some-token", blocker))
    assert f"cannot write the run directory {blocker / 'runs' / 'e2e'}" in line
    assert "pass a --data-dir" in line
    assert not was_contacted(listener)


def test_a_run_name_the_server_would_refuse_makes_no_directory(
    listener: socket.socket, tmp_path: Path
) -> None:
    data_dir = tmp_path / "data"
    line = refuse(trainer_command(url_of(listener), "token", data_dir, run="../../escape"))
    assert "--run '../../escape' is not a run name" in line
    assert not (tmp_path / "escape").exists() and not data_dir.exists()
    assert not was_contacted(listener)


def test_a_run_locked_by_another_process_is_refused_before_any_request(
    listener: socket.socket, tmp_path: Path
) -> None:
    holder = lock_run_directory(tmp_path / "runs" / "e2e", "e2e")  # this test process holds it
    try:
        line = refuse(trainer_command(url_of(listener), "some-token", tmp_path))
    finally:
        holder.close()
    assert "run 'e2e'" in line and "being trained by another trainer" in line
    assert not was_contacted(listener)


def test_a_server_never_reached_ends_start_up_after_its_deadline(tmp_path: Path) -> None:
    nobody = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    command = trainer_command(nobody, "some-token", tmp_path, "--wait-server-seconds", "1")
    line = refuse(command)
    assert f"no server answers at {nobody}" in line
    assert "Connection refused" in line


def test_a_second_trainer_on_a_running_run_exits_2(server: ServerProcess, tmp_path: Path) -> None:
    daemons = Daemons()
    command = trainer_command(server.url, server.tokens["trainer"], tmp_path, *TINY)
    try:
        first = daemons.start(command, tmp_path / "first.log")
        wait_for_phase(server.client("trainer"), "e2e", "waiting_for_feedback", 1)
        line = refuse(command)
        assert f"pid {first.process.pid}" in line
        assert first.process.poll() is None  # the first one carries on
    finally:
        daemons.kill_all()


def test_a_refusal_loads_neither_torch_nor_sb3(listener: socket.socket, tmp_path: Path) -> None:
    """The start-up checks come before the heavy imports, so a mistake costs about a second."""
    script = (
        "import sys\n"
        "from trainer.daemon.startup import DaemonOptions, main\n"
        f"options = DaemonOptions(server={url_of(listener)!r}, token='t', env='{ENV}', "
        f"data_dir=__import__('pathlib').Path({str(tmp_path)!r}), flags={{'rollout_steps': 9}})\n"
        "code = main(options)\n"
        "print(code, 'torch' in sys.modules, 'stable_baselines3' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=False
    )
    assert result.stdout.split() == ["2", "False", "False"], result.stderr
    assert "fewer than one episode" in result.stderr
