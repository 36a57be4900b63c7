"""Demonstrations in a real browser: upload (valid and invalid), list, play, rank in tiers,
delete, reload; and demonstrations recorded by playing with the arrow keys, step by step and
in real time."""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest

from server.arrays import encode_npz
from server.client import LeopardAPIError
from tests.support.server_process import ServerProcess
from tests.webui.support import SCREEN, open_demos, record_episode, register_env, screenshot, ui_for
from trainer.envs.ref import EnvRef

pytestmark = pytest.mark.browser
ENV = "leopard/CliffWalking-v0"
UPLOADED_TOAST = "File uploaded successfully"  # viser's, shown even when the server refused


def upload_through_page(page: Any, button: str, path: Path) -> None:
    with page.expect_file_chooser() as chooser:
        page.get_by_role("button", name=button).click()
    chooser.value.set_files(str(path))


def choose_tier(page: Any, demo_id: int, tier: str) -> None:
    page.get_by_label(f"Tier of #{demo_id}", exact=True).click()
    page.get_by_role("option", name=tier, exact=True).click()


@contextmanager
def recorder_page(server: ServerProcess, browser: Any, tmp_path: Path) -> Iterator[Any]:
    """The demonstrations tab of a UI of ``server`` (CliffWalking registered), in a new page."""
    register_env(server.client("admin"), ENV)
    with ui_for(server, tmp_path) as ui:
        page = browser.new_page(viewport=SCREEN)
        open_demos(page, ui.url)
        yield page


def test_upload_list_rank_and_reload(server: ServerProcess, browser: Any, tmp_path: Path) -> None:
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
    bobs = server.client(server.token("labeller", "bob"))
    foreign = bobs.upload_demonstration(ENV, "negative", record_episode(ENV, 20, seed=5)).id
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not an npz archive at all" * 10)
    with ui_for(server, tmp_path) as ui:
        page = browser.new_page(viewport=SCREEN)
        open_demos(page, ui.url)
        note = page.get_by_text("Note", exact=True).locator("xpath=following::input[1]")
        note.fill("a long good walk")
        upload_through_page(page, "Upload positive demo (.npz)", good)
        page.get_by_text("positive demonstration #").wait_for(timeout=30_000)
        uploaded = max(d.id for d in labeller.list_demonstrations(ENV, "positive"))
        page.get_by_role("button", name=f"Play #{uploaded}").wait_for()  # it is in the list
        page.get_by_text(f"a long good walk · #{uploaded} · 40 steps").wait_for()
        assert note.input_value() == ""  # the note went with that upload
        # viser's own "uploaded" toast is not shown: the page's one line says what happened.
        assert not any(toast.is_visible() for toast in page.get_by_text(UPLOADED_TOAST).all())

        upload_through_page(page, "Upload negative demo (.npz)", garbage)
        page.get_by_text("Not stored.").wait_for(timeout=30_000)
        refused = page.get_by_text("The server said").inner_text()
        assert "not a readable .npz archive" in refused and "allow_pickle" not in refused
        assert not any(toast.is_visible() for toast in page.get_by_text(UPLOADED_TOAST).all())

        upload_through_page(page, "Upload negative demo (.npz)", bad)
        page.get_by_text(refusal.value.detail).wait_for(timeout=30_000)
        assert [d.id for d in labeller.list_demonstrations(ENV, "negative")] == [foreign]

        # Only one's own demonstrations can be deleted.
        assert page.get_by_role("button", name=f"Delete #{foreign}").count() == 0
        page.get_by_role("button", name=f"Delete #{others[1]}").click()
        page.get_by_text(f"Deleted positive demonstration #{others[1]}").wait_for(timeout=30_000)
        assert others[1] not in [d.id for d in labeller.list_demonstrations(ENV, "positive")]
        others.pop()

        tiers = {others[0]: "2", uploaded: "1"}
        for demo_id, tier in tiers.items():
            choose_tier(page, demo_id, tier)
        page.get_by_role("button", name="Save positive ranking").click()
        page.get_by_text("the positive ranking.").wait_for(timeout=30_000)
        page.get_by_role("button", name=f"Play #{uploaded}").click()
        # It plays to its last step (40), not only the first ones.
        whole = f"*demonstration-{uploaded}-0-40-*"
        deadline = time.monotonic() + 30
        while not list(ui.cache_dir.glob(whole)) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert list(ui.cache_dir.glob(whole)), "the whole demonstration was never rendered"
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
    assert ranking.tiers == [[uploaded], [others[0]]]


def test_a_demonstration_recorded_with_the_arrow_keys_reaches_the_server(
    server: ServerProcess, browser: Any, tmp_path: Path
) -> None:
    labeller = server.client("labeller")
    with recorder_page(server, browser, tmp_path) as page:
        page.get_by_text("move up").wait_for(timeout=30_000)  # the key map is shown
        page.get_by_role("button", name="Start recording").click()
        page.get_by_text("Recording: 0 steps").wait_for(timeout=30_000)
        # Up, right, right, then down into the cliff (which puts the agent back on the start).
        for count, key in enumerate(["ArrowUp", "ArrowRight", "ArrowRight", "ArrowDown"], 1):
            page.keyboard.press(key)
            page.get_by_text(f"Recording: {count} steps").wait_for(timeout=30_000)
        screenshot(page, "demonstrations-recording")
        page.get_by_role("button", name="Keep as positive demo").click()
        page.get_by_text("Stored the recording as positive demonstration").wait_for(timeout=30_000)
    (demo,) = labeller.list_demonstrations(ENV, "positive")
    arrays = labeller.get_demonstration_arrays(demo.id)
    assert arrays["actions"].tolist() == [0, 1, 1, 2]  # CliffWalking: 0 up, 1 right, 2 down
    assert arrays["observations"].tolist() == [36, 24, 25, 26, 36]
    assert arrays["rewards"].tolist()[-1] == -100  # the fall into the cliff


def recorded_steps(page: Any) -> int:
    """The step count of the recording on the page ("Recording: N steps · …")."""
    text = page.get_by_text(re.compile(r"^Recording: \d+ steps")).first.inner_text()
    return int(re.search(r"Recording: (\d+) steps", text).group(1))  # type: ignore[union-attr]


def wait_for_steps(page: Any, at_least: int) -> None:
    page.wait_for_function(
        """n => [...document.querySelectorAll('p')].some(p => {
            const m = p.innerText.match(/^Recording: (\\d+) steps/);
            return m && Number(m[1]) >= n;
        })""",
        arg=at_least,
        timeout=60_000,
    )


def replay(env_id: str, actions: list[int]) -> tuple[list[int], list[float]]:
    """The observations and rewards that ``actions`` give in a fresh env."""
    with EnvRef(env_id).make() as env:
        observation, _ = env.reset(seed=0)
        observations, rewards = [int(observation)], []
        for action in actions:
            observation, reward, *_ = env.step(action)
            observations.append(int(observation))
            rewards.append(float(reward))
    return observations, rewards


def test_a_demonstration_played_in_real_time_is_stored_as_played(
    server: ServerProcess, browser: Any, tmp_path: Path
) -> None:
    labeller = server.client("labeller")
    with recorder_page(server, browser, tmp_path) as page:
        page.get_by_label("Play mode", exact=True).click()
        page.get_by_role("option", name="in real time", exact=True).click()
        # The key map says what happens with no arrow pressed: CliffWalking has no "do nothing".
        page.get_by_text("it waits for the first arrow").wait_for(timeout=30_000)
        assert page.get_by_label("Steps per second", exact=True).input_value() == "4"  # render_fps
        page.get_by_role("button", name="Start recording").click()
        page.get_by_text("waiting for the first arrow").last.wait_for(timeout=30_000)
        assert recorded_steps(page) == 0

        # Up keeps going up (into the top wall, where it stays), then right along the top row.
        page.keyboard.press("ArrowUp")
        wait_for_steps(page, 4)
        page.keyboard.press("ArrowRight")
        page.get_by_text("in real time: → move right").wait_for(timeout=30_000)
        turned = recorded_steps(page)  # no up after this
        wait_for_steps(page, turned + 3)
        page.keyboard.press("Space")  # pause: the count holds until Space again
        page.get_by_text("paused (Space resumes)").wait_for(timeout=30_000)
        paused_at = recorded_steps(page)
        page.keyboard.press("Space")
        wait_for_steps(page, paused_at + 1)
        page.get_by_role("button", name="Pause [space]").click()
        page.get_by_text("paused (Space resumes)").wait_for(timeout=30_000)
        shown = recorded_steps(page)
        screenshot(page, "demonstrations-recording-real-time")
        page.get_by_role("button", name="Keep as positive demo").click()
        page.get_by_text("Stored the recording as positive demonstration").wait_for(timeout=30_000)
    (demo,) = labeller.list_demonstrations(ENV, "positive")
    arrays = labeller.get_demonstration_arrays(demo.id)
    actions = arrays["actions"].tolist()
    assert len(actions) == shown  # what the page showed when paused is what was stored
    assert len(arrays["observations"]) == shown + 1 and len(arrays["rewards"]) == shown
    ups = actions.index(1)  # CliffWalking: 0 up, 1 right
    assert ups >= 4 and actions == [0] * ups + [1] * (shown - ups)
    assert shown - ups >= 4  # right before the pause, and again after it
    observations, rewards = replay(ENV, actions)
    assert arrays["observations"].tolist() == observations
    assert arrays["rewards"].tolist() == rewards
