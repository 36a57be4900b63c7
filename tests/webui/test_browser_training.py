"""The training view in a real browser: a run's status and plots once the trainer reports."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from tests.support.server_process import ServerProcess
from tests.webui.support import SCREEN, register_env, screenshot, ui_for

pytestmark = pytest.mark.browser
ENV = "leopard/CliffWalking-v0"


def test_training_view_shows_status_and_plots_after_an_iteration(
    server: ServerProcess, browser: Any, tmp_path: Path
) -> None:
    register_env(server.client("admin"), ENV)
    trainer = server.client("trainer")
    with ui_for(server, tmp_path) as ui:
        page = browser.new_page(viewport=SCREEN)
        page.goto(ui.url)
        page.get_by_role("tab", name="Training").click()
        page.get_by_text("Waiting for the trainer to report a run").wait_for(timeout=60_000)
        assert page.locator(".uplot").count() == 0

        history: list[dict[str, float]] = [  # as the trainer daemon writes it
            {"iteration": 1, "reward_steps": 20, "true_return_mean": -1250.0},
            {"iteration": 1, "feedback_preferences": 8, "feedback_negative": 1},
            {"iteration": 1, "reward_step": 0, "reward_loss": 0.9},
            {"iteration": 1, "reward_step": 19, "reward_loss": 0.4},
            {"iteration": 2, "reward_steps": 10, "true_return_mean": -120.0},
            {"iteration": 2, "feedback_preferences": 16, "feedback_negative": 2},
            {"iteration": 2, "reward_step": 0, "reward_loss": 0.5},
            {"iteration": 2, "reward_step": 9, "reward_loss": 0.1},
        ]
        trainer.put_run(
            "cliff-seed-0",
            env=ENV,
            phase="training_agent",
            iteration=1,
            progress=0.5,
            metrics=history,
        )
        page.get_by_text("phase training agent").wait_for(timeout=30_000)
        status = page.get_by_text("phase training agent").inner_text()
        assert "cliff-seed-0" in status and "iteration 1" in status
        page.locator(".uplot").nth(2).wait_for(timeout=30_000)
        titles = page.locator(".uplot .u-title").all_inner_texts()
        assert titles == [
            "Feedback the trainer had, per iteration",
            "True return of the agent, per iteration",
            "Reward-model loss per training step",
        ]
        legend = page.locator(".uplot .u-legend").all_inner_texts()
        assert "preferences (strict)" in legend[0] and "negative demos" in legend[0]
        assert "mean per episode" in legend[1]
        assert "iteration 1" in legend[2] and "iteration 2" in legend[2]
        screenshot(page, "training")
