"""Status reporting: phase changes go out at once, progress is throttled, failures are resent."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from server.client import ServerUnavailable
from trainer.daemon.status import RunStatus, StatusReporter


class Server:
    """Stands in for the runs API: records what was published, can be switched off."""

    def __init__(self) -> None:
        self.published: list[RunStatus] = []
        self.up = True

    def __call__(self, status: RunStatus) -> None:
        if not self.up:
            raise ServerUnavailable("connection refused")
        self.published.append(status)


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


def test_phases_go_out_at_once_and_progress_is_throttled() -> None:
    server, clock = Server(), Clock()
    reporter = StatusReporter(server, show_bar=False, min_interval=1.0, clock=clock)
    reporter.phase("training_reward", iteration=2)
    reporter.progress(0.1)
    reporter.progress(0.2)  # same instant: held back
    clock.now = 1.5
    reporter.progress(0.3)
    assert [(s.phase, s.iteration, s.progress) for s in server.published] == [
        ("training_reward", 2, 0.0),
        ("training_reward", 2, 0.3),
    ]


def test_a_new_count_of_answers_needed_goes_out_at_once_and_a_new_phase_clears_it() -> None:
    server, clock = Server(), Clock()
    reporter = StatusReporter(server, show_bar=False, min_interval=1.0, clock=clock)
    reporter.phase("waiting_for_feedback", iteration=1)
    reporter.progress(0.0, answers_needed=3)
    reporter.progress(0.0, answers_needed=3)  # the same count within the interval: held back
    reporter.progress(1 / 3, answers_needed=2)
    reporter.phase("training_reward", iteration=1)
    assert [(s.phase, s.answers_needed) for s in server.published] == [
        ("waiting_for_feedback", None),
        ("waiting_for_feedback", 3),
        ("waiting_for_feedback", 2),
        ("training_reward", None),
    ]


def test_a_failed_publish_does_not_raise_and_the_next_one_catches_up() -> None:
    server, clock = Server(), Clock()
    reporter = StatusReporter(server, show_bar=False, clock=clock)
    server.up = False
    reporter.phase("waiting_for_feedback", iteration=1)  # does not raise
    assert server.published == []
    server.up = True
    reporter.progress(0.5, message="1/2 answers")  # not throttled: nothing went out yet
    assert [(s.phase, s.progress) for s in server.published] == [("waiting_for_feedback", 0.5)]


def test_records_accumulate_and_become_tensorboard_scalars(tmp_path: Path) -> None:
    server = Server()
    reporter = StatusReporter(server, tensorboard_dir=tmp_path, show_bar=False)
    reporter.record({"iteration": 1, "stop": "converged"}, scalars={"reward/loss": 2.5}, step=1)
    reporter.record(
        {"iteration": 2, "loss": math.inf}, scalars={"reward/loss": 1.5, "return": math.nan}, step=2
    )
    reporter.close()
    assert server.published[-1].metrics == (
        {"iteration": 1, "stop": "converged"},
        {"iteration": 2, "loss": None},  # the runs API takes no infinities
    )
    events = EventAccumulator(str(tmp_path))
    events.Reload()
    assert [(e.step, e.value) for e in events.Scalars("reward/loss")] == [(1, 2.5), (2, 1.5)]
    assert events.Tags()["scalars"] == ["reward/loss"]


def test_progress_outside_the_unit_interval_is_rejected() -> None:
    with pytest.raises(ValueError, match="progress"):
        RunStatus(progress=1.5)
