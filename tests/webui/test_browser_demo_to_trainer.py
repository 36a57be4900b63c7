"""A demonstration recorded by keyboard in the browser is in the trainer's next ordering.

A real server, the real trainer daemon (tiny CliffWalking budget: two iterations), a real
`leopard ui` process and Debian chromium: between the daemon's iterations a labeller plays a
demonstration in the browser and keeps it as negative; iteration 2 trains on it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.daemon.support import (
    ENV,
    TINY,
    Daemons,
    answer_queries,
    orderings,
    trainer_command,
    wait_for,
)
from tests.support.server_process import ServerProcess
from tests.webui.support import SCREEN, open_demos, ui_for, wait_text

pytestmark = [pytest.mark.browser, pytest.mark.e2e]
QUERIES = 2


@pytest.fixture
def daemons() -> Iterator[Daemons]:
    started = Daemons()
    yield started
    started.kill_all()


def record_by_keyboard(page: Any, keys: list[str]) -> None:
    """Play the env step by step with ``keys`` and keep it as a negative demonstration."""
    page.get_by_text("move up").wait_for(timeout=30_000)
    page.get_by_role("button", name="Start recording").click()
    wait_text(page, "Recording: 0 steps")
    for count, key in enumerate(keys, 1):
        page.keyboard.press(key)
        wait_text(page, f"Recording: {count} steps")
    page.get_by_role("button", name="Keep as negative demo").click()
    wait_text(page, "Stored the recording as negative demonstration")


def test_a_demo_recorded_in_the_browser_is_in_the_next_ordering(
    server: ServerProcess, browser: Any, tmp_path: Path, daemons: Daemons
) -> None:
    labeller, trainer = server.client("labeller"), server.client("trainer")
    every_iteration = ("--queries-per-iteration", str(QUERIES), "--wait-min-answers", str(QUERIES))
    command = trainer_command(
        server.url, server.tokens["trainer"], tmp_path, *TINY, *every_iteration
    )
    daemon = daemons.start(command, tmp_path / "daemon.log")
    answer_queries(labeller, ["a", "b"])
    wait_for(
        lambda: (tmp_path / "runs/e2e/orderings/iteration-0001.json").exists(),
        timeout=120,
        what="the orderings of iteration 1",
    )
    with ui_for(server, tmp_path) as ui:
        page = browser.new_page(viewport=SCREEN)
        open_demos(page, ui.url)
        # Up, right, right, then down into the cliff: a failure to learn from.
        record_by_keyboard(page, ["ArrowUp", "ArrowRight", "ArrowRight", "ArrowDown"])
    (demo,) = labeller.list_demonstrations(ENV, "negative")
    arrays = labeller.get_demonstration_arrays(demo.id)
    assert arrays["actions"].tolist() == [0, 1, 1, 2]  # CliffWalking: 0 up, 1 right, 2 down
    assert arrays["observations"].tolist() == [36, 24, 25, 26, 36]

    answer_queries(labeller, ["b", "a"])  # the answers iteration 2 waits for
    assert daemon.wait(timeout=180) == 0, daemon.output()
    assert orderings(tmp_path, "e2e", 1)["demonstrations"] == {"positive": [], "negative": []}
    assert orderings(tmp_path, "e2e", 2)["demonstrations"] == {
        "positive": [],
        "negative": [demo.id],
    }
    # The trainer's own report of what iteration 2 trained on (the runs API's metrics).
    metrics = trainer.get_run("e2e").metrics
    negatives = {
        m["iteration"]: m["feedback_negative"] for m in metrics if "feedback_negative" in m
    }
    assert negatives == {1: 0, 2: 1}
