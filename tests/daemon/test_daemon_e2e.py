"""The trainer daemon as a real process against a real server on a temporary SQLite file.

The test plays the labeller through the client, as the web UI would. Budgets are tiny
(CliffWalking, two iterations of 1024 steps) so the whole file stays within CI's time.
"""

from __future__ import annotations

import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from server.client import LeopardAPIError, LeopardClient
from server.schemas import FeedbackItem
from tests.daemon.support import (
    ENV,
    TINY,
    Daemons,
    answer_queries,
    feed,
    orderings,
    run_phase,
    server_rows,
    trainer_command,
    wait_for,
    wait_for_phase,
)
from tests.support.server_process import ServerProcess
from trainer.daemon.checkpoint import CheckpointStore
from trainer.daemon.state import DaemonState
from trainer.envs.cliff_walking import transition
from trainer.loop_state import LoopState

pytestmark = pytest.mark.e2e

UP, RIGHT, DOWN = 0, 1, 2


@pytest.fixture
def daemons() -> Iterator[Daemons]:
    started = Daemons()
    yield started
    started.kill_all()


def cliff_demo(actions: list[int]) -> dict[str, np.ndarray]:
    """A CliffWalking demonstration from the start cell, in the npz format."""
    cells, rewards = [36], []
    for action in actions:
        cell, reward, _fell = transition(cells[-1], action)
        cells.append(cell)
        rewards.append(reward)
    return {
        "observations": np.asarray(cells, dtype=np.int64),
        "actions": np.asarray(actions, dtype=np.int64),
        "rewards": np.asarray(rewards),
    }


def strict_answers(
    items: list[FeedbackItem], answer_ids: set[int] | None = None
) -> list[dict[str, Any]]:
    """The feed's strict preferences as the daemon's orderings file states them."""
    out = []
    for item in items:
        p = item.preference
        if p is None or p.choice not in ("a", "b"):
            continue
        if answer_ids is not None and p.answer_id not in answer_ids:
            continue
        a = [p.fragment_a.trajectory_id, p.fragment_a.start, p.fragment_a.length]
        b = [p.fragment_b.trajectory_id, p.fragment_b.start, p.fragment_b.length]
        better, worse = (a, b) if p.choice == "a" else (b, a)
        out.append(
            {"answer_id": p.answer_id, "query_id": p.query_id, "better": better, "worse": worse}
        )
    return out


def answers_needed(trainer: LeopardClient) -> int | None:
    """What the run says it still needs; None before it exists."""
    try:
        return trainer.get_run("e2e").answers_needed
    except LeopardAPIError:
        return None


def test_feedback_given_between_iterations_is_used_in_the_next(
    server: ServerProcess, tmp_path: Path, daemons: Daemons
) -> None:
    labeller = server.client("labeller")
    command = trainer_command(
        server.url,
        server.tokens["trainer"],
        tmp_path,
        *TINY,
        "--queries-per-iteration",
        "3",
        "--wait-min-answers",
        "3",
    )
    daemon = daemons.start(command, tmp_path / "daemon.log")
    trainer = server.client("trainer")
    # The run tells people how many answers it still needs, and the count drops as they come.
    wait_for(lambda: answers_needed(trainer) == 3, timeout=90, what="3 answers needed")
    answer_queries(labeller, ["a"])
    wait_for(lambda: answers_needed(trainer) == 2, timeout=30, what="2 answers needed")
    answer_queries(labeller, ["b", "equal"])
    first = wait_for(
        lambda: (tmp_path / "runs/e2e/orderings/iteration-0001.json").exists(),
        timeout=90,
        what="the orderings of iteration 1",
    )
    assert first
    # Between iterations: demonstrations, a ranking, and answers to the new queries.
    good = labeller.upload_demonstration(ENV, "positive", cliff_demo([UP] + [RIGHT] * 11 + [DOWN]))
    better = labeller.upload_demonstration(ENV, "positive", cliff_demo([UP, RIGHT, RIGHT, DOWN]))
    bad = labeller.upload_demonstration(ENV, "negative", cliff_demo([RIGHT, RIGHT]))
    labeller.put_ranking(ENV, "positive", [[good.id], [better.id]])
    answer_queries(labeller, ["b", "skip", "a"])
    assert daemon.wait(timeout=120) == 0, daemon.output()

    items = feed(server.client("trainer"))
    answers = [item.preference for item in items if item.preference is not None]
    assert len(answers) == 6
    one, two = orderings(tmp_path, "e2e", 1), orderings(tmp_path, "e2e", 2)
    first_three = {p.answer_id for p in answers[:3]}
    assert one["preferences"] == strict_answers(items, first_three)
    assert one["equal"] == [answers[2].answer_id]
    assert one["demonstrations"] == {"positive": [], "negative": []}
    # Iteration 2 trains on every answer so far and on the demonstrations given in between.
    assert two["preferences"] == strict_answers(items)
    assert two["equal"] == [answers[2].answer_id]
    assert two["skipped"] == [answers[4].answer_id]
    assert two["demonstrations"] == {"positive": [good.id, better.id], "negative": [bad.id]}
    stored = server.client("trainer").get_ranking(ENV, "positive")
    assert stored is not None
    assert two["rankings"] == {"positive": stored.tiers, "negative": []}
    assert stored.tiers == [[good.id], [better.id]]


# Reward training that does not converge early (App. B.1.2's rule made unreachable), so each
# iteration's reward phase lasts long enough to be interrupted.
SLOW_REWARD = """
[reward_training]
tolerance = 1e-12
patience = 100000
max_epochs_smallest = 100
"""


def test_sigkill_in_reward_and_agent_training_then_resume_without_duplicates(
    server: ServerProcess, tmp_path: Path, daemons: Daemons
) -> None:
    config = tmp_path / "slow.toml"
    config.write_text(SLOW_REWARD)
    trainer = server.client("trainer")
    labeller = server.client("labeller")
    queries = 4
    command = trainer_command(
        server.url,
        server.tokens["trainer"],
        tmp_path,
        *TINY,
        "--config",
        str(config),
        "--queries-per-iteration",
        str(queries),
        "--wait-min-answers",
        str(queries),
    )
    store = CheckpointStore(tmp_path / "runs/e2e/checkpoints")

    daemon = daemons.start(command, tmp_path / "daemon-1.log")
    answer_queries(labeller, ["a", "b", "a", "b"])
    wait_for_phase(trainer, "e2e", "training_reward", 1)
    daemon.kill()
    latest = store.latest()
    assert latest is not None and latest.meta["iteration"] == 0

    daemon = daemons.start(command, tmp_path / "daemon-2.log")
    wait_for_phase(trainer, "e2e", "waiting_for_feedback", 2, timeout=120)
    answer_queries(labeller, ["b", "a", "a", "b"])
    wait_for_phase(trainer, "e2e", "training_agent", 2)
    daemon.kill()
    latest = store.latest()
    assert latest is not None and latest.meta["iteration"] == 1
    assert "resuming run e2e from checkpoint 000000-it0000" in daemon.output()

    daemon = daemons.start(command, tmp_path / "daemon-3.log")
    assert daemon.wait(timeout=120) == 0, daemon.output()
    assert "resuming run e2e from checkpoint 000001-it0001" in daemon.output()
    assert run_phase(trainer, "e2e") == ("finished", 2)

    # Every query and trajectory exactly once, though iterations 1 and 2 each ran twice.
    assert server_rows(server, "SELECT count(*) FROM queries") == [(2 * queries,)]
    final = store.latest()
    assert final is not None
    state, loop = DaemonState.load(final.path), LoopState.load(final.path)
    stored = server_rows(server, "SELECT id FROM trajectories WHERE run = ?", "e2e")
    assert len(stored) == len(loop.pool) + len(loop.new_trajectories)
    assert set(state.pool_ids) <= {row[0] for row in stored}
    # No feedback lost: the last iteration trained on every answer the server holds.
    all_answers = strict_answers(feed(trainer))
    assert len(all_answers) == 2 * queries
    assert orderings(tmp_path, "e2e", 2)["preferences"] == all_answers


FAST_RETRY = """
[retry]
initial = 0.2
maximum = 1.0
"""


def test_sigterm_stops_cleanly_and_a_server_outage_is_ridden_out(
    server: ServerProcess, tmp_path: Path, daemons: Daemons
) -> None:
    config = tmp_path / "retry.toml"
    config.write_text(FAST_RETRY)
    command = trainer_command(
        server.url,
        server.tokens["trainer"],
        tmp_path,
        *TINY,
        "--iterations",
        "1",
        "--config",
        str(config),
        "--queries-per-iteration",
        "2",
        "--wait-min-answers",
        "2",
    )
    trainer = server.client("trainer")
    daemon = daemons.start(command, tmp_path / "daemon-1.log")
    wait_for_phase(trainer, "e2e", "waiting_for_feedback", 1)
    daemon.process.send_signal(signal.SIGTERM)
    assert daemon.wait(timeout=30) == 0, daemon.output()
    assert run_phase(trainer, "e2e") == ("stopped", 1)

    daemon = daemons.start(command, tmp_path / "daemon-2.log")
    wait_for(
        lambda: "resuming run e2e from checkpoint 000000-it0000" in daemon.output(),
        timeout=60,
        what="the daemon to resume",
    )
    wait_for_phase(trainer, "e2e", "waiting_for_feedback", 1)
    server.kill()
    wait_for(
        lambda: "feedback feed failed" in daemon.output(),
        timeout=30,
        what="the daemon to notice the server is gone",
    )
    time.sleep(1.0)  # a few retries while it is away
    assert daemon.process.poll() is None
    server.start()
    answer_queries(server.client("labeller"), ["a", "b"])
    assert daemon.wait(timeout=120) == 0, daemon.output()
    assert run_phase(trainer, "e2e") == ("finished", 1)
    # The resumed run re-sent the same queries and rollouts; the server kept one of each.
    assert server_rows(server, "SELECT count(*) FROM queries") == [(2,)]
    final = CheckpointStore(tmp_path / "runs/e2e/checkpoints").latest()
    assert final is not None
    loop = LoopState.load(final.path)
    stored = server_rows(server, "SELECT count(*) FROM trajectories WHERE run = ?", "e2e")
    assert stored == [(len(loop.pool) + len(loop.new_trajectories),)]


def test_the_random_rollouts_report_how_far_they_are(
    server: ServerProcess, tmp_path: Path, daemons: Daemons
) -> None:
    """A long first phase (a million random steps) shows its steps on the runs API, so the
    page can say how far the cold start is; SIGTERM still stops it part way."""
    command = trainer_command(
        server.url, server.tokens["trainer"], tmp_path, *TINY, "--rollout-steps", "3000000"
    )
    trainer = server.client("trainer")
    daemon = daemons.start(command, tmp_path / "daemon.log")

    def part_way() -> str | None:
        try:
            run = trainer.get_run("e2e")
        except LeopardAPIError:
            return None
        started = run.phase == "rolling_out" and 0 < run.progress < 1
        return run.message if started else None

    message = wait_for(part_way, timeout=60, what="progress through the random rollouts")
    done, steps = (int(n) for n in message.removesuffix(" steps").split("/"))
    assert steps == 1_000_000 and 0 < done < steps
    daemon.process.send_signal(signal.SIGTERM)
    assert daemon.wait(timeout=30) == 0, daemon.output()
    assert run_phase(trainer, "e2e") == ("stopped", 0)


@pytest.mark.parametrize(
    ("case", "expected"),
    [
        ("unknown env", "unknown env 'leopard/Nope-v0'"),
        ("env not on the server", "is not registered on the server"),
        ("wrong token", "rejected the token"),
        ("labeller token", "needs a trainer or admin token"),
        ("bad config file", "unknown key 'iteratons'"),
    ],
)
def test_bad_config_fails_at_start_with_one_clear_line(
    module_server: ServerProcess, tmp_path: Path, case: str, expected: str
) -> None:
    server = module_server  # one server for every case: none of them may change it
    token = server.tokens["trainer"]
    extra: list[str] = []
    if case == "wrong token":
        token = "not-a-token"
    elif case == "labeller token":
        token = server.tokens["labeller"]
    elif case == "env not on the server":
        extra = ["--no-register"]
    elif case == "bad config file":
        (tmp_path / "bad.toml").write_text("iteratons = 3\n")
        extra = ["--config", str(tmp_path / "bad.toml")]
    command = trainer_command(server.url, token, tmp_path, *extra)
    if case == "unknown env":
        command[command.index(ENV)] = "leopard/Nope-v0"
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("leopard trainer: error: ")
    assert expected in lines[0]
    assert server_rows(server, "SELECT count(*) FROM envs") == [(0,)]
