"""`leopard up` under bad input and crashes, as real processes over HTTP.

- bad input (env, database URL, a flag the trainer refuses): one line on stderr, exit 2, no
  process left;
- the server SIGKILLed: restarted, the trainer and the UI carry on, an answer sent while it was
  away is stored once; the launcher SIGKILLed: no child survives it;
- SIGINT at random moments of reward and agent training: everything stops, and the next `up`
  resumes without losing an answer or a recorded trajectory, or storing a trajectory twice.
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from server.client import LeopardAPIError, LeopardClient, ServerUnavailable
from server.npz import decode_npz
from tests.daemon.support import answer_queries
from tests.e2e.test_up import alive, free_port, wait_for
from trainer.daemon.checkpoint import CheckpointStore
from trainer.daemon.runlock import lock_run_directory
from trainer.loop_state import LoopState, trajectory_digest
from trainer.types import Trajectory
from webui.outbox import AnswerOutbox, PendingAnswer

pytestmark = pytest.mark.e2e

ENV = "leopard/CliffWalking-v0"
HORIZON = 250
N_ENVS = 4  # CliffWalking's PPO trains on 4 envs


class Up:
    """One `leopard up` process on a data directory, its log in a file."""

    def __init__(self, data_dir: Path, *flags: str, oracle: bool = False) -> None:
        self.data_dir, self.port = data_dir, free_port()
        argv = [
            sys.executable,
            "-m",
            "leopard.cli",
            "up",
            "--env",
            ENV,
            "--data-dir",
            str(data_dir),
        ]
        argv += ["--port", str(self.port), "--ui-port", str(free_port()), "--seed", "0", *flags]
        argv += ["--oracle"] if oracle else []
        data_dir.mkdir(parents=True, exist_ok=True)
        self.log = data_dir.parent / f"up-{time.monotonic_ns()}.log"
        with self.log.open("w") as out:
            self.process = subprocess.Popen(argv, stdout=out, stderr=subprocess.PIPE, text=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def client(self, role: str) -> LeopardClient:
        tokens = json.loads((self.data_dir / "tokens.json").read_text())
        return LeopardClient(self.url, tokens[role])

    def pid(self, name: str) -> int | None:
        path = self.data_dir / "pids" / f"{name}.pid"
        return int(path.read_text()) if path.exists() else None

    def pids(self) -> list[int]:
        return [int(p.read_text()) for p in (self.data_dir / "pids").glob("*.pid")]

    def run_phase(self) -> tuple[str, int] | None:
        try:
            runs = self.client("trainer").list_runs(ENV)
        except (LeopardAPIError, ServerUnavailable, FileNotFoundError):
            return None
        return (runs[0].phase, runs[0].iteration) if runs else None

    def wait_phase(self, phase: str, *, timeout: float = 300) -> int:
        def reached() -> bool:
            now = self.run_phase()
            return now is not None and now[0] == phase

        wait_for(reached, timeout=timeout, what=f"phase {phase}")
        now = self.run_phase()
        return now[1] if now else 0

    def finish(self, timeout: float = 60) -> tuple[int, str]:
        _, err = self.process.communicate(timeout=timeout)
        return self.process.returncode, err

    def kill_everything(self) -> None:
        with contextlib.suppress(ProcessLookupError):
            self.process.kill()
        self.process.wait()
        for pid in self.pids():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(pid, signal.SIGKILL)


@pytest.fixture
def stacks() -> Iterator[list[Up]]:
    started: list[Up] = []
    yield started
    for stack in started:
        stack.kill_everything()
        print(stack.log.read_text()[-3000:])


def rows(data_dir: Path, sql: str) -> list[tuple[Any, ...]]:
    with sqlite3.connect(data_dir / "leopard.db") as connection:
        return connection.execute(sql).fetchall()


def stored_trajectories(data_dir: Path) -> Counter[str]:
    """The content digest of every trajectory row on the server."""
    sql = "SELECT b.data FROM trajectories t JOIN blobs b ON b.id = t.blob_id"
    arrays = [decode_npz(data) for (data,) in rows(data_dir, sql)]
    return Counter(trajectory_digest(Trajectory.from_arrays(a)) for a in arrays)


def recorded_trajectories(data_dir: Path) -> Counter[str]:
    """The content digest of every trajectory the trainer's latest checkpoint holds: its
    pool, the latest phase's rollouts, and the episodes of an agent phase stopped part way."""
    (run,) = data_dir.glob("runs/*")
    latest = CheckpointStore(run / "checkpoints").latest()
    assert latest is not None
    state = LoopState.load(latest.path)
    phase = [] if state.agent_phase is None else state.agent_phase.episodes
    return Counter(map(trajectory_digest, state.pool + state.new_trajectories + phase))


@pytest.mark.parametrize(
    ("case", "flags", "expected"),
    [
        ("unknown env", ["--env", "leopard/NoSuchEnv-v0"], "unknown env 'leopard/NoSuchEnv-v0'"),
        ("unknown dialect", ["--db", "nosuchdialect://x/y"], "'nosuchdialect'"),
        ("PostgreSQL away", ["--db", "postgresql+psycopg://u:p@127.0.0.1:{port}/db"], "refused"),
        ("bad flag", ["--wait-min-answers", "-1"], "command line: wait.min_answers"),
        ("one port for two", ["--port", "8765", "--ui-port", "8765"], "must differ"),
        ("no such port", ["--port", "99999"], "--port must lie in 1..65535, got 99999"),
    ],
)
def test_bad_input_stops_everything_with_one_line_and_exit_2(
    tmp_path: Path, stacks: list[Up], case: str, flags: list[str], expected: str
) -> None:
    flags = [flag.format(port=free_port()) for flag in flags]
    stack = Up(tmp_path / "data", *flags)
    stacks.append(stack)
    code, err = stack.finish()
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1, err
    assert expected in err
    assert "restarting" not in stack.log.read_text()  # bad input is not retried
    assert stack.pid("ui") is None  # nothing started after the one that failed
    assert not any(alive(pid) for pid in stack.pids())


def test_a_data_directory_that_cannot_be_written_is_bad_input(
    tmp_path: Path, stacks: list[Up]
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    for data_dir, expected in [
        (blocker, "it is a file, not a directory"),
        (blocker / "data", "cannot be created or written in (Not a directory)"),
    ]:
        stack = Up(tmp_path / "data", "--data-dir", str(data_dir))  # the last one counts
        stacks.append(stack)
        code, err = stack.finish()
        assert code == 2, err
        assert err.strip() == f"leopard up: error: --data-dir {data_dir}: {expected}"


@pytest.mark.parametrize("flag", ["--port", "--ui-port"])
def test_a_port_in_use_stops_everything_with_one_line_naming_it(
    tmp_path: Path, stacks: list[Up], flag: str
) -> None:
    """As when an earlier `up` still runs: the second must not start children that would talk
    to the first one's server."""
    with socket.create_server(("127.0.0.1", 0)) as holder:
        port = holder.getsockname()[1]
        stack = Up(tmp_path / "data", flag, str(port))
        stacks.append(stack)
        code, err = stack.finish()
    assert code == 2, err
    (line,) = err.strip().splitlines()
    assert line.startswith(f"leopard up: error: cannot listen on 127.0.0.1:{port} ({flag})")
    assert "already in use" in line and f"pass another {flag}" in line
    assert stack.pid("server") is None and stack.pid("trainer") is None


def test_a_trainer_refusing_to_start_stops_the_launcher_at_once(
    tmp_path: Path, stacks: list[Up]
) -> None:
    """The trainer's exit 2 (here: its run is locked, as by an orphan of an earlier `up`)
    is bad input the trainer alone can see: no restart, no UI, the trainer's line, exit 2."""
    data_dir = tmp_path / "data"
    holder = lock_run_directory(data_dir / "runs" / "CliffWalking-v0-s0", "CliffWalking-v0-s0")
    try:
        stack = Up(tmp_path / "data", "--data-dir", str(data_dir))  # the last one counts
        stacks.append(stack)
        code, err = stack.finish()
    finally:
        holder.close()
    assert code == 2, err
    assert err.strip().splitlines() == [err.strip()]
    assert err.startswith("leopard trainer: error: run 'CliffWalking-v0-s0'")
    log = stack.log.read_text()
    assert "trainer stopped on bad input" in log and "restarting" not in log
    assert stack.pid("server") is not None and stack.pid("ui") is None
    assert not any(alive(pid) for pid in stack.pids())


def test_a_killed_server_is_restarted_and_an_answer_sent_meanwhile_is_stored_once(
    tmp_path: Path, stacks: list[Up]
) -> None:
    flags = ["--iterations", "2", "--rollout-steps", "3072", "--queries-per-iteration", "4"]
    stack = Up(tmp_path / "data", *flags, "--wait-min-answers", "4", "--wait-poll-seconds", "0.2")
    stacks.append(stack)
    stack.wait_phase("waiting_for_feedback")
    labeller = stack.client("labeller")
    lease = labeller.lease_query(env=ENV)
    assert lease is not None
    server, trainer, ui = stack.pid("server"), stack.pid("trainer"), stack.pid("ui")
    assert server is not None and trainer is not None and ui is not None

    os.kill(server, signal.SIGKILL)
    refused: list[Exception] = []
    outbox = AnswerOutbox(lambda: labeller, refused.append, retry_seconds=0.5)
    with pytest.raises(ServerUnavailable):
        outbox.send(PendingAnswer(lease.query_id, "a", 2.0))
    wait_for(lambda: stack.pid("server") != server, timeout=60, what="the server's restart")
    wait_for(lambda: outbox.pending == 0, timeout=60, what="the kept answer to be stored")
    query = lease.query_id
    assert rows(stack.data_dir, f"SELECT choice FROM answers WHERE query_id = {query}") == [("a",)]
    assert refused == []  # stored once, never refused
    assert stack.pid("trainer") == trainer and stack.pid("ui") == ui  # both carried on
    assert alive(trainer) and alive(ui)

    answer_queries(labeller, ["b", "b", "b"])  # the rest: the trainer must carry on with them
    wait_for(lambda: (stack.run_phase() or ("", 0))[1] >= 2, timeout=300, what="the next iteration")

    # One line per iteration in the launcher's log; the wait for people is counted apart.
    line = next(x for x in stack.log.read_text().splitlines() if "iteration 1/2: " in x)
    assert line.startswith("[trainer]") and "true return" in line and "4 preferences" in line
    assert "waited" in line and "trained" in line

    children = stack.pids()
    stack.process.kill()  # SIGKILL: no handler of the launcher runs
    stack.process.wait()
    wait_for(lambda: not any(alive(pid) for pid in children), timeout=10, what="children to die")


def test_sigint_at_random_moments_then_up_resumes_without_loss_or_duplicates(
    tmp_path: Path, stacks: list[Up]
) -> None:
    seed = int(os.environ.get("LEOPARD_TEST_SEED", random.SystemRandom().randrange(1 << 30)))
    rng = random.Random(seed)
    iterations, rollout_steps, queries = 3, 16_000, 16
    flags = ["--iterations", str(iterations), "--rollout-steps", str(rollout_steps)]
    flags += ["--queries-per-iteration", str(queries), "--wait-min-answers", str(queries)]
    # Reward training that runs its full epoch cap: long enough to be caught in the act.
    config = tmp_path / "slow-reward.toml"
    config.write_text("[reward_training]\ntolerance = 1e-12\npatience = 100000\n")
    flags += ["--config", str(config)]
    data_dir = tmp_path / "data"
    stored: set[int] = set()
    recorded: Counter[str] = Counter()
    stops = [("training_reward", 0.2), ("training_agent", 1.5)]
    for phase, longest_wait in stops:
        stack = Up(data_dir, *flags, oracle=True)
        stacks.append(stack)
        stack.wait_phase(phase)
        time.sleep(rng.uniform(0.0, longest_wait))
        children = stack.pids()
        stack.process.send_signal(signal.SIGINT)
        code, err = stack.finish(timeout=30)
        assert code == 0, (seed, err)
        assert not any(alive(pid) for pid in children), seed
        answers = {row[0] for row in rows(data_dir, "SELECT id FROM answers")}
        assert stored <= answers, seed  # nothing acknowledged was lost
        stored = answers
        recorded |= recorded_trajectories(data_dir)

    stack = Up(data_dir, *flags, oracle=True)
    stacks.append(stack)
    stack.wait_phase("finished", timeout=600)
    stack.process.send_signal(signal.SIGINT)
    assert stack.finish(timeout=30)[0] == 0
    # Every trajectory the trainer recorded, before a stop or since, is on the server once.
    on_server = stored_trajectories(data_dir)
    assert on_server == recorded_trajectories(data_dir), seed
    assert not recorded - on_server, seed
    # A stop in agent training drops the episodes then in progress: they live only in the
    # stopped process's envs, were never recorded, and the resumed phase's envs start afresh,
    # so the run may complete up to one episode per env fewer.
    expected = rollout_steps // HORIZON
    trajectories = sum(on_server.values())
    assert expected - len(stops) * N_ENVS <= trajectories <= expected, seed  # none twice
    assert rows(data_dir, "SELECT COUNT(*) FROM queries")[0][0] == iterations * queries, seed
    orderings = sorted(data_dir.glob("runs/*/orderings/*.json"))
    used = json.loads(orderings[-1].read_text())
    used_ids = {p["answer_id"] for p in used["preferences"] + used["equal"] + used["skipped"]}
    assert stored <= used_ids, seed  # every answer acknowledged before a stop was trained on
