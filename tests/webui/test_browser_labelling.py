"""A labeller in a real browser, against a real server and a real `leopard ui` process."""

from __future__ import annotations

import itertools
import time
from pathlib import Path
from typing import Any

import pytest

from server.schemas import Choice
from tests.support.server_process import ServerProcess
from tests.webui.support import make_queries, query_on_screen, register_env, screenshot, ui_for
from webui.undo import REPEAT_SECONDS

pytestmark = pytest.mark.browser
ENV = "leopard/CliffWalking-v0"
BUTTONS: dict[Choice, str] = {
    "a": "Left is better [1]",
    "b": "Right is better [2]",
    "equal": "Equal [3]",
    "skip": "Can't tell [4]",
}
KEYS: dict[Choice, str] = {"a": "1", "b": "2", "equal": "3", "skip": "4"}


def wait_for_answered(page: Any, count: int) -> None:
    page.get_by_text(f"Answered: {count} ·").wait_for(timeout=30_000)


def distinct_frames(page: Any, seconds: float) -> set[str]:
    """The clip image's sources seen over ``seconds`` (each frame is a new blob URL)."""
    image = page.locator("img[src^='blob:']").first
    seen = set()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        seen.add(image.get_attribute("src"))
        time.sleep(0.05)
    return seen


def pause_and_scrub(page: Any) -> None:
    """P pauses (the picture holds still), the frame box seeks, the button plays again."""
    page.keyboard.press("P")
    page.get_by_role("button", name="Play [P]").wait_for(timeout=10_000)
    time.sleep(0.3)  # frames already on their way
    held = distinct_frames(page, 1.0)
    assert len(held) == 1, "paused clips still move"
    frame_box = page.locator("input:visible").first  # the Frame slider's number box
    frame_box.fill("7")
    frame_box.press("Enter")
    page.wait_for_function(
        "old => document.querySelector(\"img[src^='blob:']\").src !== old", arg=held.pop()
    )
    assert len(distinct_frames(page, 0.5)) == 1  # it moved to the frame, and stays there
    page.get_by_role("button", name="Play [P]").click()  # keys go to the box while it has focus
    page.get_by_role("button", name="Pause [P]").wait_for(timeout=10_000)
    assert len(distinct_frames(page, 1.0)) >= 2


def test_labeller_answers_ten_by_click_and_ten_by_key(
    server: ServerProcess, browser: Any, tmp_path: Path
) -> None:
    register_env(server.client("admin"), ENV)
    trainer = server.client("trainer")
    query_ids = make_queries(trainer, ENV, 22)
    token = server.token("labeller", "alice")
    choices = list(itertools.islice(itertools.cycle(BUTTONS), 20))
    with ui_for(server, tmp_path, token=token) as ui:
        page = browser.new_page(viewport={"width": 1400, "height": 1000})
        page.goto(ui.url)
        page.get_by_role("button", name=BUTTONS["a"]).wait_for(timeout=60_000)
        assert len(distinct_frames(page, 2.0)) >= 3, "the clips are not playing"
        width = page.locator("img[src^='blob:']").first.evaluate("image => image.naturalWidth")
        assert width == 2 * 474 + 12  # two CliffWalking clips side by side, with the gap
        screenshot(page, "labelling")
        pause_and_scrub(page)
        shown = []
        for index, choice in enumerate(choices):
            shown.append(query_on_screen(page))
            if index < 10:
                page.get_by_role("button", name=BUTTONS[choice]).click()
            else:
                page.keyboard.press(KEYS[choice])
            wait_for_answered(page, index + 1)
            time.sleep(2 * REPEAT_SECONDS)  # the next answer is a person's, not a repeat
        screenshot(page, "labelling-after-20")
    assert shown == query_ids[:20]  # the server leases them by priority, highest first
    page_items = trainer.feedback(ENV, limit=100).items
    preferences = [item.preference for item in page_items if item.preference is not None]
    assert len(preferences) == 20
    assert {p.query_id: p.choice for p in preferences} == dict(zip(shown, choices, strict=True))
    assert all(p.labeller == "alice" and p.seconds > 0 for p in preferences)
