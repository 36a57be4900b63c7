"""Demonstrations in a real browser: upload (valid and invalid), list, rank in tiers, reload."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from server.arrays import encode_npz
from server.client import LeopardAPIError
from tests.support.server_process import ServerProcess
from tests.webui.support import chromium, record_episode, register_env, running_ui, screenshot

pytestmark = pytest.mark.browser
ENV = "leopard/CliffWalking-v0"


def upload_through_page(page: Any, button: str, path: Path) -> None:
    with page.expect_file_chooser() as chooser:
        page.get_by_role("button", name=button).click()
    chooser.value.set_files(str(path))


def choose_tier(page: Any, demo_id: int, tier: str) -> None:
    page.get_by_label(f"Tier of #{demo_id}", exact=True).click()
    page.get_by_role("option", name=tier, exact=True).click()


def open_demos(page: Any, url: str) -> None:
    page.goto(url)
    page.get_by_role("tab", name="Demonstrations").click()
    page.get_by_role("button", name="Upload positive demo (.npz)").wait_for(timeout=60_000)


def test_upload_list_rank_and_reload(server: ServerProcess, tmp_path: Path) -> None:
    register_env(server.client("admin"), ENV)
    labeller = server.client("labeller")
    good = tmp_path / "good.npz"
    good.write_bytes(encode_npz(record_episode(ENV, 40, seed=1)))
    bad_arrays = record_episode(ENV, 40, seed=2)
    bad_arrays["actions"] = bad_arrays["actions"][:-3]  # 37 actions for 41 observations
    bad = tmp_path / "bad.npz"
    bad.write_bytes(encode_npz(bad_arrays))
    with pytest.raises(LeopardAPIError) as refusal:  # what the server says about that file
        labeller.upload_demonstration(ENV, "positive", bad.read_bytes())
    others = [
        labeller.upload_demonstration(ENV, "positive", record_episode(ENV, 30, seed=s)).id
        for s in (3, 4)
    ]
    with (
        chromium() as browser,
        running_ui(
            server.url, tmp_path / "cache", token=server.tokens["labeller"], log=tmp_path / "ui.log"
        ) as ui,
    ):
        page = browser.new_page(viewport={"width": 1400, "height": 1400})
        open_demos(page, ui.url)
        upload_through_page(page, "Upload positive demo (.npz)", good)
        page.get_by_text("positive demonstration #").wait_for(timeout=30_000)
        uploaded = max(d.id for d in labeller.list_demonstrations(ENV, "positive"))
        page.get_by_role("button", name=f"Play #{uploaded}").wait_for()  # it is in the list

        upload_through_page(page, "Upload negative demo (.npz)", bad)
        page.get_by_text("Not stored.").wait_for(timeout=30_000)
        assert refusal.value.detail in page.get_by_text("The server said").inner_text()
        assert labeller.list_demonstrations(ENV, "negative") == []

        tiers = {others[0]: "1", uploaded: "1", others[1]: "2"}
        for demo_id, tier in tiers.items():
            choose_tier(page, demo_id, tier)
        page.get_by_role("button", name="Save positive ranking").click()
        page.get_by_text("the positive ranking.").wait_for(timeout=30_000)
        page.get_by_role("button", name=f"Play #{uploaded}").click()
        page.get_by_text(f"Playing #{uploaded}").wait_for(timeout=30_000)
        screenshot(page, "demonstrations")

        page.reload()
        open_demos(page, ui.url)
        for demo_id, tier in tiers.items():
            box = page.get_by_label(f"Tier of #{demo_id}", exact=True)
            box.wait_for(timeout=30_000)
            assert box.input_value() == tier
        screenshot(page, "demonstrations-reloaded")
    ranking = labeller.get_ranking(ENV, "positive")
    assert ranking is not None
    assert [sorted(tier) for tier in ranking.tiers] == [sorted([others[0], uploaded]), [others[1]]]
