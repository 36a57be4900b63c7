"""`leopard up --oracle` on envs beyond the paper's five, one from each family, with real
processes over HTTP at a tiny budget: each run finishes its iterations with every query answered
by the oracle, its trajectories last exactly the horizon, the server's registration holds what
another process needs to make the env, a clip of an answered fragment is drawn from the
server's arrays alone in this (another) process, and the web UI shows a new query's clips to a
labeller in a real browser.

Classic control, toy text and the example env run in CI; Box2D and MuJoCo (SAC, slower) are
marked ``slow``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from server.client import LeopardClient
from server.schemas import FragmentRef
from tests.e2e.test_up import free_port
from tests.webui.support import chromium, running_ui
from trainer.envs.ref import env_of
from trainer.envs.render import render_fragment

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
ITERATIONS = 2
QUERIES = 6


@dataclass(frozen=True)
class Case:
    env: str
    name: str  # on the server
    horizon: int
    render_path: str
    rollout_steps: int
    extra: list[str] = field(default_factory=list)


CASES = [
    Case("CartPole-v1", "CartPole-v1", 500, "replay", 3000, ["--n-envs", "2"]),
    Case("FrozenLake-v1", "FrozenLake-v1", 100, "replay", 600),
    Case(
        "examples.reach:ReachTarget", "examples-reach/ReachTarget", 40, "replay", 600,
        ["--horizon", "40", "--task", "move the dot onto the red target"],
    ),
    pytest.param(
        Case("BipedalWalker-v3", "BipedalWalker-v3", 60, "replay", 360, ["--horizon", "60"]),
        marks=pytest.mark.slow,
    ),
    pytest.param(
        Case("Hopper-v5", "Hopper-v5", 60, "mujoco_state", 360, ["--horizon", "60"]),
        marks=pytest.mark.slow,
    ),
]  # fmt: skip


def run_up(case: Case, data_dir: Path, log: Path) -> tuple[int, str]:
    port = free_port()
    argv = [
        sys.executable, "-m", "leopard.cli", "up", "--oracle", "--env", case.env,
        "--data-dir", str(data_dir), "--port", str(port), "--ui-port", str(free_port()),
        "--seed", "0", "--iterations", str(ITERATIONS), "--rollout-steps", str(case.rollout_steps),
        "--queries-per-iteration", str(QUERIES), "--wait-min-answers", str(QUERIES),
        "--exit-when-trained", *case.extra,
    ]  # fmt: skip
    environment = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    with log.open("w") as handle:
        code = subprocess.run(
            argv, cwd=ROOT, env=environment, stdout=handle, stderr=subprocess.STDOUT, timeout=900
        ).returncode
    return code, f"http://127.0.0.1:{port}"


def serve(data_dir: Path, port: int) -> subprocess.Popen[bytes]:
    """The finished run's server again, to read what it stored."""
    from tests.support.processes import wait_until_answering

    db = f"sqlite:///{data_dir / 'leopard.db'}"
    process = subprocess.Popen(
        [sys.executable, "-m", "leopard.cli", "server", "--db", db, "--port", str(port)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    wait_until_answering(
        process, f"http://127.0.0.1:{port}/api/v1/health", name="server", timeout=60
    )
    return process


def clips_in_browser(server_url: str, token: str, tmp_path: Path) -> int:
    """Open the labelling page; return how many distinct frames the clip image showed (the
    buttons may come before the clips: MuJoCo draws slowly in software GL)."""
    import time

    with (
        running_ui(server_url, tmp_path / "cache", token=token, log=tmp_path / "ui.log") as ui,
        chromium() as browser,
    ):
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(ui.url)
        page.get_by_role("button", name="Left is better [1]").wait_for(timeout=120_000)
        image = page.locator("img[src^='blob:']").first
        seen: set[str | None] = set()
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and len(seen) < 3:
            seen.add(image.get_attribute("src"))
            time.sleep(0.05)
        return len(seen)


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.env)
def test_leopard_up_teaches_an_env_beyond_the_paper(case: Case, tmp_path: Path) -> None:
    from tests.support.processes import stop_process

    data_dir, log = tmp_path / "data", tmp_path / "up.log"
    code, _ = run_up(case, data_dir, log)
    output = log.read_text()
    assert code == 0, output[-4000:]
    assert f"horizon {case.horizon}" in output  # the inferred settings were printed
    port = free_port()
    server = serve(data_dir, port)
    try:
        tokens = json.loads((data_dir / "tokens.json").read_text())
        with LeopardClient(f"http://127.0.0.1:{port}", tokens["trainer"]) as client:
            public = client.get_env(case.name)
            run = client.list_runs(case.name)[0]
            queries = client.list_queries(case.name, open_only=False)
            feed = client.feedback(case.name, after=0, limit=1000)
            preferences = [i.preference for i in feed.items if i.preference is not None]
            arrays = client.get_trajectory_arrays(preferences[0].fragment_a.trajectory_id)
            # From the episodes' starts, before any early end holds the picture still (or,
            # within one trajectory, from its start and its end).
            a, b = preferences[0].fragment_a, preferences[-1].fragment_b
            first = FragmentRef(trajectory_id=a.trajectory_id, start=0, length=a.length)
            start = case.horizon - b.length if b.trajectory_id == a.trajectory_id else 0
            second = FragmentRef(trajectory_id=b.trajectory_id, start=start, length=b.length)
            client.create_query(case.name, first, second, priority=1.0)
        shown = clips_in_browser(f"http://127.0.0.1:{port}", tokens["labeller"], tmp_path)
    finally:
        stop_process(server)
    assert shown > 1, "the UI showed no playing clips"
    assert run.phase == "finished" and run.iteration == ITERATIONS
    assert len(queries) == ITERATIONS * QUERIES
    assert len(preferences) == len(queries)  # the oracle answered every query
    assert {p.labeller for p in preferences} == {"local-oracle"}
    assert public.horizon == case.horizon and public.render_path == case.render_path
    if "--task" in case.extra:
        assert public.task == case.extra[case.extra.index("--task") + 1]
    assert len(arrays["actions"]) == case.horizon  # fixed horizon, early ends absorbed
    fragment = preferences[0].fragment_a
    frames = render_fragment(
        env_of(public), arrays, fragment.start, fragment.length, width=160, height=120
    )
    assert frames.shape == (fragment.length + 1, 120, 160, 3)
    assert np.ptp(frames) > 0  # a picture, not a blank frame
