"""The labelling view's words about progress, and its guard against repeated answers."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from server.schemas import QueueStats, RunPublic, TaskQueue
from webui.progress import Progress, nothing_to_label_text, pick_run, trainer_text, waiting
from webui.undo import RepeatGuard

NOW = datetime(2026, 1, 1, tzinfo=UTC)


def run(
    name: str, env: str = "e", *, phase: str = "rolling_out", minutes: int = 0, **kw
) -> RunPublic:
    return RunPublic(
        name=name,
        env=env,
        phase=phase,
        created_at=NOW,
        updated_at=NOW + timedelta(minutes=minutes),
        **kw,
    )


def test_waiting_sums_what_this_labeller_can_lease_over_every_task() -> None:
    queue = QueueStats(
        tasks=[
            TaskQueue(env="a", run="r1", open=9, available=4, leased_by_others=5),
            TaskQueue(env="b", run=None, open=3, available=3, leased_by_others=0),
        ]
    )
    assert waiting(queue) == 7


def test_the_run_shown_is_the_named_one_else_the_latest_of_the_env() -> None:
    runs = [run("old", "e", minutes=1), run("new", "e", minutes=5), run("other", "f", minutes=9)]
    names = [getattr(pick_run(runs, e, r), "name", None) for e, r in [("e", "old"), ("e", None)]]
    assert names == ["old", "new"]
    assert getattr(pick_run(runs, None, None), "name", None) == "other"
    assert pick_run([], "e", None) is None


def test_trainer_line_says_what_it_does_and_needs() -> None:
    busy = run("r", phase="waiting_for_feedback", message="collecting answers", answers_needed=6)
    line = trainer_text(busy)
    assert "collecting answers" in line and "**6** more answers" in line
    assert "has the answers it needs" in trainer_text(run("r", answers_needed=0))
    assert "training reward" in trainer_text(run("r", phase="training_reward"))
    # How far goes beside what it does, which stays named.
    cold = trainer_text(run("r", phase="rolling_out", message="12000/256000 steps"))
    assert "*rolling out* (12000/256000 steps)" in cold


def test_a_finished_run_says_so_instead_of_promising_pairs() -> None:
    done = Progress(answered=3, waiting=0, run=run("r", phase="finished", iteration=8))
    assert "has finished" in trainer_text(done.run)
    text = nothing_to_label_text(done)
    assert "finished" in text and "appear" not in text
    assert "trainer to start" in nothing_to_label_text(Progress(answered=0, waiting=0))


def test_pairs_waiting_on_the_server_are_not_called_nothing_to_label() -> None:
    busy = run("r", phase="waiting_for_feedback")
    assert "trainer is working" in nothing_to_label_text(Progress(0, 0, run=busy))
    tasks = (
        TaskQueue(env="a", run="r1", open=30, available=30, leased_by_others=0),
        TaskQueue(env="b", run=None, open=2, available=2, leased_by_others=0),
    )
    progress = Progress(answered=0, waiting=32, run=busy, tasks=tasks)
    text = nothing_to_label_text(progress)
    assert "32 pairs wait" in text and "Nothing to label" not in text
    # With a task chosen, only its pairs count.
    assert "30 pairs wait" in nothing_to_label_text(progress, ("a", None))
    assert "2 pairs wait" in nothing_to_label_text(progress, ("b", None))
    assert "trainer is working" in nothing_to_label_text(progress, ("a", "r2"))
    # Before the first answer from the server the page does not claim a trainer is working.
    assert "trainer is working" not in nothing_to_label_text(None)
    assert "appear" in nothing_to_label_text(Progress(answered=0, waiting=0, run=run("r")))


def test_repeat_guard_takes_one_of_a_double_press_and_the_next_real_one() -> None:
    guard = RepeatGuard(0.4)
    assert guard.accept(10.0)
    assert not guard.accept(10.018)  # a double key press 18 ms apart
    assert not guard.accept(10.39)
    assert guard.accept(10.5)
