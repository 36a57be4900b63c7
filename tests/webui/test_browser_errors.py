"""Errors show as plain words in the page, and the page recovers by itself when the cause goes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.support.server_process import ROLES, ServerProcess, temporary_database
from tests.webui.support import (
    make_queries,
    register_env,
    running_ui,
    screenshot,
    token_field,
    ui_for,
)

pytestmark = pytest.mark.browser
ENV = "leopard/CliffWalking-v0"
LEFT = "Left is better [1]"


def assert_no_stack_trace(page: object) -> None:
    text = page.inner_text("body")  # type: ignore[attr-defined]
    assert "Traceback" not in text and 'File "' not in text


def test_server_down_then_up_bad_token_then_good_nothing_then_something(
    browser: Any, tmp_path: Path
) -> None:
    with temporary_database(tmp_path) as url:
        server = ServerProcess(url, log_path=tmp_path / "server.log")
        server.tokens = {role: server.token(role, f"test-{role}") for role in ROLES}
        with ui_for(server, tmp_path) as ui:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(ui.url)
            page.get_by_text("Cannot reach the feedback server").wait_for(timeout=60_000)
            assert_no_stack_trace(page)
            screenshot(page, "error-server-down")

            server.start()  # the page signs in by itself; the queue is empty
            try:
                # No trainer has reported a run: the page says it waits for one to start.
                page.get_by_text("Nothing to label yet: waiting for a trainer").wait_for(
                    timeout=30_000
                )
                assert not page.get_by_text("Cannot reach the feedback server").is_visible()
                screenshot(page, "error-nothing-to-label")

                register_env(server.client("admin"), ENV)
                make_queries(server.client("trainer"), ENV, 2)
                page.get_by_role("button", name=LEFT).wait_for(timeout=30_000)
                assert not page.get_by_text("Nothing to label").first.is_visible()

                # A second browser without a remembered token, at a UI with a bad default token.
                with running_ui(server.url, tmp_path / "cache", token="not-a-token") as bad_ui:
                    other = browser.new_page(viewport={"width": 1400, "height": 1000})
                    other.goto(bad_ui.url)
                    other.get_by_text("Your token was rejected").wait_for(timeout=60_000)
                    assert_no_stack_trace(other)
                    screenshot(other, "error-token-rejected")
                    token_field(other).fill(server.token("labeller", "bo"))
                    other.get_by_role("button", name="Sign in").click()
                    other.get_by_text("Signed in as bo").wait_for(timeout=30_000)
                    assert not other.get_by_text("Your token was rejected").is_visible()
                    other.reload()  # the token is remembered by this browser
                    other.get_by_text("Signed in as bo").wait_for(timeout=30_000)
            finally:
                server.stop()
