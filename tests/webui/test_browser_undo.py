"""No accidental answers, undo, a changeable history and true progress, in a real browser.

A real server, a real `leopard ui` process and Debian chromium; every check reads the server.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import pytest

from server.client import LeopardClient
from tests.support.server_process import ServerProcess
from tests.webui.support import (
    SCREEN,
    make_queries,
    query_on_screen,
    record_episode,
    register_env,
    screenshot,
    token_field,
    ui_for,
    wait_text,
)
from webui.undo import REPEAT_SECONDS

pytestmark = pytest.mark.browser
ENV = "leopard/CliffWalking-v0"
TASK = "Walk from S to the goal G along the shortest path that never steps onto the cliff."
LEFT = "Left is better [1]"


def next_pair(page: Any, previous: int) -> int:
    """Wait until a pair other than ``previous`` is on screen, and past the repeat guard."""
    page.wait_for_function(
        "old => document.querySelector('[data-query]')?.dataset.query !== String(old)",
        arg=previous,
        timeout=30_000,
    )
    time.sleep(2 * REPEAT_SECONDS)  # a real person's next answer, not a repeat
    return query_on_screen(page)


def stored(api: LeopardClient) -> dict[int, str]:
    """The labeller's answers on the server: query id -> choice."""
    return {record.query_id: record.choice for record in api.list_answers(limit=100)}


def test_double_answers_undo_history_and_progress(
    server: ServerProcess, browser: Any, tmp_path: Path
) -> None:
    register_env(server.client("admin"), ENV)
    server.client("admin").update_env(ENV, task=TASK)
    trainer = server.client("trainer")
    make_queries(trainer, ENV, 12)
    trainer.put_run(
        "test",
        env=ENV,
        phase="waiting_for_feedback",
        message="waiting for answers",
        answers_needed=5,
    )
    token = server.token("labeller", "alice")
    alice = server.client(token)
    with ui_for(server, tmp_path, token=token) as ui:
        page = browser.new_page(viewport=SCREEN)
        page.goto(ui.url)
        page.get_by_role("button", name=LEFT).wait_for(timeout=60_000)
        wait_text(page, TASK)
        wait_text(page, "needs 5 more answers")
        screenshot(page, "labelling")

        # A double click gives one answer, and the page says which.
        first = query_on_screen(page)
        page.get_by_role("button", name=LEFT).dblclick()
        wait_text(page, f"You answered pair #{first}: Left is better")
        second = next_pair(page, first)
        assert stored(alice) == {first: "a"}

        # A double key press gives one answer.
        page.keyboard.press("2")
        page.keyboard.press("2")
        wait_text(page, f"You answered pair #{second}: Right is better")
        third = next_pair(page, second)
        assert stored(alice) == {first: "a", second: "b"}
        wait_text(page, "Answered: 2 ·")

        # The trainer's needed-answers number, as the trainer reports it.
        trainer.put_run("test", env=ENV, phase="waiting_for_feedback", answers_needed=3)
        wait_text(page, "needs 3 more answers")

        # Undo by key takes the last answer back on the server.
        page.keyboard.press("U")
        wait_text(page, f"your answer to pair #{second} is taken back")
        assert stored(alice) == {first: "a"}
        wait_text(page, "Answered: 1 ·")

        # Changing the first answer in the history changes the stored answer.
        page.get_by_label(f"Answer to pair #{first}", exact=True).click()
        page.get_by_role("option", name="Equal", exact=True).click()
        wait_text(page, f"Changed your answer to pair #{first} to Equal")
        assert stored(alice) == {first: "equal"}

        # Once a trainer has used an answer, Undo is refused and the page says why.
        assert query_on_screen(page) == third
        page.get_by_role("button", name="Equal [3]").click()
        wait_text(page, f"You answered pair #{third}: Equal")
        answer_ids = [record.id for record in alice.list_answers(limit=100)]
        trainer.consume_feedback(ENV, run="test", iteration=1, answer_ids=answer_ids)
        page.get_by_role("button", name="Undo last answer [U]").click()
        refusal = wait_text(page, f"Cannot undo pair #{third}")
        assert "already trained on this answer" in refusal.inner_text()
        assert stored(alice) == {first: "equal", third: "equal"}
        wait_text(page, "used by run test in iteration 1")
        screenshot(page, "labelling-history")

        # "This clip is a failure" keeps the shown fragment as a negative demonstration.
        shown = query_on_screen(page)
        query = trainer.get_query(shown)
        page.get_by_role("button", name="Right clip is a failure").click()
        wait_text(page, "as negative demonstration #")
        (demo,) = alice.list_demonstrations(ENV, "negative")
        assert demo.uploader == "alice"
        assert demo.source_trajectory_id == query.fragment_b.trajectory_id
        assert (demo.source_start, demo.length) == (query.fragment_b.start, query.fragment_b.length)

        # After a reload the counts are the server's, not the page's.
        page.reload()
        page.get_by_role("button", name=LEFT).wait_for(timeout=60_000)
        answered = alice.whoami().answers
        available = sum(task.available for task in alice.queue_stats().tasks)
        assert answered == 2
        wait_text(page, f"Answered: {answered} · Waiting: {available}")
    # Nothing that is not an error is logged as one (a reload included).
    log = (tmp_path / "ui.log").read_text()
    assert "error" not in log.lower() and "warning" not in log.lower(), log


def test_mujoco_clips_fill_most_of_the_page(
    server: ServerProcess, browser: Any, tmp_path: Path
) -> None:
    cheetah = "leopard/HalfCheetah-v4"
    register_env(server.client("admin"), cheetah)
    make_queries(server.client("trainer"), cheetah, 2)
    token = server.token("labeller", "carol")
    with ui_for(server, tmp_path, token=token) as ui:
        page = browser.new_page(viewport=SCREEN)
        page.goto(ui.url)
        page.get_by_role("button", name=LEFT).wait_for(timeout=90_000)
        # The frames replace the image's source many times a second: measure it in one go.
        box = page.evaluate(
            "() => document.querySelector(\"img[src^='blob:']\").getBoundingClientRect().toJSON()"
        )
        assert box["width"] >= 0.8 * 1400  # two clips across the page, not a third of it
        assert box["y"] + box["height"] <= 900  # and the whole of them on the first screen
        page.keyboard.press("P")  # a still page: a busy machine's screenshot needs one
        page.get_by_role("button", name="Play [P]").wait_for(timeout=30_000)
        screenshot(page, "labelling-halfcheetah")


def test_second_tab_choice_of_task_and_sign_out(
    server: ServerProcess, browser: Any, tmp_path: Path
) -> None:
    admin, trainer = server.client("admin"), server.client("trainer")
    register_env(admin, ENV)
    register_env(admin, ENV, name="cliff-b")  # a second task on the same server
    make_queries(trainer, ENV, 4)
    arrays = record_episode(ENV, 64, seed=9)
    other = trainer.upload_trajectory("cliff-b", arrays, run="b-run", iteration=0)
    for k in range(2):
        trainer.create_query("cliff-b", (other.id, 0, 16), (other.id, 16 * (k + 1), 16))
    token = server.token("labeller", "dora")
    with ui_for(server, tmp_path, token=token) as ui:
        # Two tabs of one browser share its storage; two contexts are two browsers.
        first = browser.new_context(viewport=SCREEN).new_page()
        second = first.context.new_page()
        for page in (first, second):
            page.goto(ui.url)
            page.get_by_role("button", name=LEFT).wait_for(timeout=60_000)
        shown = query_on_screen(first)
        assert query_on_screen(second) == shown  # one lease per labeller: the same pair

        # Answered in one tab, the other tab says so and moves on.
        first.get_by_role("button", name=LEFT).click()
        wait_text(second, f"Pair #{shown} was answered in another tab or window")
        assert next_pair(second, shown) != shown  # it moves on (times out if it does not)

        # Pairs of two tasks wait: the labeller picks one, and the next pairs are of it.
        first.get_by_label("Label pairs of", exact=True).click()
        first.get_by_role("option", name="cliff-b · run b-run", exact=True).click()
        time.sleep(2 * REPEAT_SECONDS)
        first.get_by_role("button", name=LEFT).click()
        wait_text(first, "cliff-b · run b-run")
        heading = first.locator("[data-query]").inner_text()
        assert "cliff-b" in heading

        # Signing out forgets the token in this browser; another labeller signs in.
        first.get_by_role("button", name="Sign out / switch labeller").click()
        wait_text(first, "Signed out.")
        first.reload()
        wait_text(first, "Signed out.")
        assert first.get_by_role("tab", name="Label").count() == 0
        token_field(first).fill(server.token("labeller", "eve"))
        first.get_by_role("button", name="Sign in").click()
        wait_text(first, "Signed in as eve")
        first.get_by_role("button", name=LEFT).wait_for(timeout=60_000)
