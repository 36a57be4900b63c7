"""Real processes and real data for the web UI's tests: env trajectories, a `leopard ui` process,
and a headless Debian chromium."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np

import trainer.envs
from server.client import LeopardClient
from server.schemas import EnvPublic
from tests.support.processes import stop_process, wait_until_answering
from tests.support.server_process import ServerProcess, free_port
from trainer.envs.ref import EnvRef

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
# Every view at 1400x900, kept as CI artifacts (the directory is made by the tests).
SCREENSHOTS = Path(__file__).resolve().parents[2] / "build" / "screenshots"
SCREEN = {"width": 1400, "height": 900}


def record_episode(env_id: str, n_steps: int, *, seed: int) -> dict[str, np.ndarray]:
    """A random-action trajectory in the npz format, with the env's render arrays."""
    env = gymnasium.make(env_id)
    env.action_space.seed(seed)
    observation, info = env.reset(seed=seed)
    observations, actions, rewards = [observation], [], []
    render: dict[str, list[np.ndarray]] = {k: [v] for k, v in info["render_state"].items()}
    constants = dict(info["render_constants"])
    for _ in range(n_steps):
        action = env.action_space.sample()
        observation, reward, _, _, info = env.step(action)
        observations.append(observation)
        actions.append(action)
        rewards.append(reward)
        for key, value in info["render_state"].items():
            render[key].append(value)
    env.close()
    arrays = {
        "observations": np.asarray(observations),
        "actions": np.asarray(actions),
        "rewards": np.asarray(rewards, dtype=np.float64),
    }
    arrays |= {f"render_{k}": np.asarray(v) for k, v in render.items()}
    arrays |= {f"render_{k}": np.asarray(v) for k, v in constants.items()}
    return arrays


def register_env(admin: LeopardClient, env_id: str, name: str | None = None) -> EnvPublic:
    """Register leopard env ``env_id`` with the server (under ``name``, default the id)."""
    defaults = trainer.envs.env_defaults(env_id)
    return admin.create_env(
        name or env_id,
        trainer.envs.array_spec(EnvRef(env_id)),
        fragment_length=defaults.fragment_length,
        gym_id=env_id,
    )


def make_queries(
    trainer_client: LeopardClient, env_id: str, n_queries: int, *, seed: int = 0
) -> list[int]:
    """Upload one random trajectory and ``n_queries`` distinct pairs of its fragments."""
    defaults = trainer.envs.env_defaults(env_id)
    length = defaults.fragment_length
    arrays = record_episode(env_id, 8 * length, seed=seed)
    trajectory = trainer_client.upload_trajectory(env_id, arrays, run="test", iteration=0)
    pairs = [(a, b) for a in range(8) for b in range(8) if a < b][:n_queries]
    assert len(pairs) == n_queries, "not enough distinct fragment pairs"
    ids = []
    for index, (a, b) in enumerate(pairs):
        query = trainer_client.create_query(
            env_id,
            (trajectory.id, a * length, length),
            (trajectory.id, b * length, length),
            priority=float(n_queries - index),  # leased in creation order
        )
        ids.append(query.id)
    return ids


@dataclass
class UIProcess:
    """A ``leopard ui`` subprocess."""

    server_url: str
    cache_dir: Path
    token: str | None = None
    ahead: int = 3
    port: int = 0
    process: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, *, timeout: float = 60.0, log: Path | None = None) -> None:
        self.port = self.port or free_port()
        command = [sys.executable, "-m", "leopard.cli", "ui", "--server", self.server_url]
        command += ["--port", str(self.port), "--cache-dir", str(self.cache_dir)]
        command += ["--ahead", str(self.ahead)]
        if self.token:
            command += ["--token", self.token]
        out = open(log, "ab") if log else subprocess.DEVNULL  # noqa: SIM115
        environment = {**os.environ, "MUJOCO_GL": "egl"}
        environment.pop("LEOPARD_TOKEN", None)
        self.process = subprocess.Popen(command, stdout=out, stderr=out, env=environment)
        wait_until_answering(self.process, self.url, name="leopard ui", timeout=timeout)

    def stop(self) -> None:
        if self.process is not None:
            stop_process(self.process)
            self.process = None


@contextmanager
def running_ui(
    server_url: str,
    cache_dir: Path,
    *,
    token: str | None = None,
    ahead: int = 3,
    log: Path | None = None,
) -> Iterator[UIProcess]:
    ui = UIProcess(server_url, cache_dir, token=token, ahead=ahead)
    ui.start(log=log)
    try:
        yield ui
    finally:
        ui.stop()


def ui_for(
    server: ServerProcess, tmp_path: Path, *, token: str | None = None
) -> AbstractContextManager[UIProcess]:
    """A `leopard ui` of ``server`` whose browsers sign in with ``token`` (default: the test
    labeller's), with its cache and its log (``ui.log``) in ``tmp_path``."""
    token = token or server.tokens["labeller"]
    return running_ui(server.url, tmp_path / "cache", token=token, log=tmp_path / "ui.log")


@contextmanager
def chromium() -> Iterator[Any]:
    """A headless Debian chromium driven by Playwright (never a downloaded browser)."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield browser
        finally:
            browser.close()


def screenshot(page: Any, name: str) -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path


def token_field(page: Any) -> Any:
    """The sign-in form's token input (found by its label: viser keeps other inputs in the
    page, such as its connection dialog's server URL, that may be visible for a moment)."""
    return page.get_by_text("Token", exact=True).locator("xpath=following::input[1]")


def wait_text(page: Any, text: str, *, timeout: float = 30_000) -> Any:
    """The first element showing ``text``, once it shows."""
    locator = page.get_by_text(text).first
    locator.wait_for(timeout=timeout)
    return locator


def query_on_screen(page: Any) -> int:
    """The id of the query whose pair is on screen."""
    return int(page.locator("[data-query]").get_attribute("data-query"))


def open_demos(page: Any, url: str) -> None:
    """Load the page and open its demonstrations tab."""
    page.goto(url)
    page.get_by_role("tab", name="Demonstrations").click()
    page.get_by_role("button", name="Upload positive demo (.npz)").wait_for(timeout=60_000)
