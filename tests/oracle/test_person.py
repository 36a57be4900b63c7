"""The oracle process answers real queries on a real server, from ground truth."""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import threading
from pathlib import Path

import gymnasium
import numpy as np
import pytest

from oracle.person import Oracle, OracleConfig
from server.client import LeopardClient
from server.schemas import FragmentRef
from tests.envs.recording import Recording, record
from tests.support.server_process import ServerProcess
from trainer.demos import DemoSet, find_demo_sets
from trainer.envs import array_spec
from trainer.envs.ref import EnvRef

CLIFF = "leopard/CliffWalking-v0"
UP, RIGHT, DOWN = 0, 1, 2
GOAL_PATH = [UP] + [RIGHT] * 11 + [DOWN]  # then stays on the goal


def scripted(actions: list[int], filler: int) -> Recording:
    env = gymnasium.make(CLIFF)
    plan = iter(actions)
    return record(env, seed=0, n_steps=250, policy=lambda e, o: next(plan, filler))


@pytest.fixture(scope="module")
def episodes(module_server: ServerProcess) -> dict[str, tuple[int, Recording]]:
    """A goal-reaching and a cliff-jumping CliffWalking episode, uploaded."""
    trainer = module_server.client("trainer")
    trainer.create_env(CLIFF, array_spec(EnvRef(CLIFF)), fragment_length=16)
    result = {}
    for name, recording in {
        "goal": scripted(GOAL_PATH, filler=DOWN),
        "cliff": scripted([], filler=RIGHT),  # straight into the cliff, every step
    }.items():
        uploaded = trainer.upload_trajectory(CLIFF, recording.arrays, run="oracle-test")
        result[name] = (uploaded.id, recording)
    return result


def shaped_return(recording: Recording, start: int, length: int) -> float:
    steps = recording.infos[1 + start : 1 + start + length]
    return float(sum(info["shaped_reward"] for info in steps))


def ask(server: ServerProcess, pairs: list[tuple[int, int, int, int]]) -> list[int]:
    """Create one query per (trajectory a, start a, trajectory b, start b), length 16."""
    trainer = server.client("trainer")
    return [
        trainer.create_query(CLIFF, (a, start_a, 16), (b, start_b, 16)).id
        for a, start_a, b, start_b in pairs
    ]


def answers(client: LeopardClient) -> dict[int, str]:
    page = client.feedback(CLIFF, limit=1000)
    return {
        item.preference.query_id: item.preference.choice
        for item in page.items
        if item.preference is not None
    }


def test_fragment_returns_are_the_shaped_ground_truth(
    module_server: ServerProcess, episodes: dict[str, tuple[int, Recording]]
) -> None:
    goal_id, goal = episodes["goal"]
    oracle = Oracle(
        module_server.client(module_server.token("labeller")), rng=np.random.default_rng(0)
    )
    for start in (0, 5, 200):
        fragment = FragmentRef(trajectory_id=goal_id, start=start, length=16)
        expected = shaped_return(goal, start, 16)
        assert oracle.fragment_return(CLIFF, fragment) == pytest.approx(expected)
    past_the_end = FragmentRef(trajectory_id=goal_id, start=240, length=16)
    with pytest.raises(ValueError, match="runs past"):
        oracle.fragment_return(CLIFF, past_the_end)


def test_the_oracle_process_answers_real_queries_and_uploads_ranked_demos(
    module_server: ServerProcess,
    episodes: dict[str, tuple[int, Recording]],
    cliff_demos: dict[str, DemoSet],
) -> None:
    goal_id, goal = episodes["goal"]
    cliff_id, _ = episodes["cliff"]
    # Clear-cut pairs (the goal run's end against cliff jumps: hundreds apart) and close ones
    # (two stretches on the goal: equal returns, so a coin flip each).
    clear = ask(module_server, [(goal_id, 200, cliff_id, 10), (cliff_id, 50, goal_id, 100)] * 10)
    close = ask(module_server, [(goal_id, 100, goal_id, 150)] * 40)
    labeller = module_server.token("labeller")
    demo_dir = next(iter(cliff_demos.values())).paths[0].parent.parent
    # What the directory holds now (other tests may have rewritten a selection since).
    demo_sets = {
        demo_set.polarity: demo_set for demo_set in find_demo_sets(demo_dir, EnvRef(CLIFF))
    }
    command = [sys.executable, "-m", "leopard.cli", "oracle", "--server", module_server.url]
    command += ["--token", labeller, "--max-answers", str(len(clear) + len(close))]
    command += ["--seed", "1", "--demos", str(demo_dir), "--env", CLIFF]
    result = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stderr
    assert f"done: {len(clear) + len(close)} answers" in result.stderr

    given = answers(module_server.client("trainer"))
    assert set(given) == set(clear) | set(close)
    assert [given[q] for q in clear] == ["a", "b"] * 10
    heads = sum(given[q] == "a" for q in close)
    assert 8 <= heads <= 32  # Binomial(40, 1/2): outside this with probability < 1e-4
    assert shaped_return(goal, 100, 16) == shaped_return(goal, 150, 16)

    admin = module_server.client("admin")
    assert sorted(demo_sets) == ["negative", "positive"]
    for polarity, demo_set in demo_sets.items():
        uploaded = admin.list_demonstrations(CLIFF, polarity)
        assert len(uploaded) == len(demo_set.paths)
        ranking = admin.get_ranking(CLIFF, polarity)
        assert ranking is not None
        by_note = {d.id: d.note for d in uploaded}
        ranked_files = [
            [by_note[i].split()[1].split("/")[1] for i in tier] for tier in ranking.tiers
        ]
        expected = [[demo_set.paths[i].name for i in tier] for tier in demo_set.tiers]
        assert ranked_files == expected


def test_the_oracle_stops_cleanly_on_ctrl_c(module_server: ServerProcess) -> None:
    lander = "leopard/LunarLander-v0"
    module_server.client("trainer").create_env(
        lander, array_spec(EnvRef(lander)), fragment_length=32
    )
    command = [sys.executable, "-m", "leopard.cli", "oracle", "--server", module_server.url]
    command += ["--token", module_server.token("labeller"), "--env", lander]
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    lines: list[str] = []
    answering = threading.Event()
    reader = threading.Thread(target=_collect, args=(process, lines, answering), daemon=True)
    reader.start()
    # Ctrl-C once it is answering (idle: no queries for this env), not while it still starts up.
    assert answering.wait(timeout=60), "".join(lines)
    process.send_signal(signal.SIGINT)
    process.wait(timeout=30)
    reader.join(timeout=5)
    stderr = "".join(lines)
    assert process.returncode == 0, stderr
    assert "stopped: 0 answers" in stderr


def _collect(process: subprocess.Popen[str], lines: list[str], answering: threading.Event) -> None:
    """Keep ``process``'s stderr lines; set ``answering`` once the oracle says it answers."""
    assert process.stderr is not None
    for line in process.stderr:
        lines.append(line)
        if "answering leopard/LunarLander-v0 queries" in line:
            answering.set()


def test_repeated_demo_uploads_are_not_duplicated(
    module_server: ServerProcess, cliff_demos: dict[str, DemoSet]
) -> None:
    demo_dir = next(iter(cliff_demos.values())).paths[0].parent.parent
    oracle = Oracle(
        module_server.client(module_server.token("labeller")),
        rng=np.random.default_rng(0),
        config=OracleConfig(env=CLIFF),
    )
    first = oracle.upload_demonstrations(demo_dir)
    second = oracle.upload_demonstrations(demo_dir)
    assert first == second
    assert sorted(first) == [(CLIFF, "negative"), (CLIFF, "positive")]


def test_a_refused_token_stops_the_oracle_with_an_error(module_server: ServerProcess) -> None:
    command = [sys.executable, "-m", "leopard.cli", "oracle", "--server", module_server.url]
    command += ["--token", "not-a-token", "--max-answers", "1"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert "the server refused: 401" in result.stderr


def test_the_oracle_logs_its_answers_per_minute_and_stops_after_max_answers(
    module_server: ServerProcess,
    episodes: dict[str, tuple[int, Recording]],
    caplog: pytest.LogCaptureFixture,
) -> None:
    goal_id, _ = episodes["goal"]
    cliff_id, _ = episodes["cliff"]
    asked = ask(module_server, [(goal_id, 30, cliff_id, 30)] * 3)
    oracle = Oracle(
        module_server.client(module_server.token("labeller")),
        rng=np.random.default_rng(3),
        config=OracleConfig(env=CLIFF, report_seconds=1e-6),
    )
    with caplog.at_level(logging.INFO, logger="leopard.oracle"):
        assert oracle.run(max_answers=3) == 3
    assert oracle.answers == {"a": 3}
    assert "answers per minute" in caplog.text
    assert oracle.answer_one() is None  # this labeller has answered everything for the env
    assert len(asked) == 3


def test_a_demos_directory_without_demonstrations_is_refused_at_once(tmp_path: Path) -> None:
    command = [sys.executable, "-m", "leopard.cli", "oracle", "--server", "http://127.0.0.1:9"]
    command += ["--token", "some-token", "--demos", str(tmp_path)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert result.stderr.strip() == (
        f"leopard oracle: error: --demos {tmp_path} holds no demonstrations made by "
        "`leopard demos make` (no */ranking.json under it)"
    )


def test_the_demonstrations_wait_for_a_server_that_is_away(
    server: ServerProcess, cliff_demos: dict[str, DemoSet]
) -> None:
    """As under `leopard up` while the server restarts: the oracle retries the upload."""
    server.client("trainer").create_env(CLIFF, array_spec(EnvRef(CLIFF)), fragment_length=16)
    server.stop()
    demo_dir = next(iter(cliff_demos.values())).paths[0].parent.parent
    command = [sys.executable, "-m", "leopard.cli", "oracle", "--server", server.url]
    command += ["--token", server.tokens["labeller"], "--max-answers", "0", "--env", CLIFF]
    process = subprocess.Popen([*command, "--demos", str(demo_dir)], stderr=subprocess.PIPE)
    assert process.stderr is not None
    first = process.stderr.readline().decode()
    assert "server unavailable" in first and "retrying the demonstrations" in first
    server.start()
    _, rest = process.communicate(timeout=120)
    assert process.returncode == 0, rest.decode()
    admin = server.client("admin")
    for polarity in ("positive", "negative"):
        assert admin.list_demonstrations(CLIFF, polarity)
        assert admin.get_ranking(CLIFF, polarity) is not None


@pytest.mark.parametrize("url", ["127.0.0.1:8000", "http://"])
def test_a_server_url_that_is_not_one_is_refused_at_once(url: str) -> None:
    """It used to retry forever, as if the server were only away."""
    command = [sys.executable, "-m", "leopard.cli", "oracle", "--server", url, "--token", "t"]
    result = subprocess.run(command, capture_output=True, text=True, timeout=60, check=False)
    assert result.returncode == 2
    assert f"--server {url!r} is not an http(s) URL with a host" in result.stderr
