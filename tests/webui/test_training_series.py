"""What the training view plots, computed from a run's metrics history."""

from __future__ import annotations

import numpy as np

from server.schemas import LabellerStats, LabellerStatsPublic
from webui.demos_view import choices_from_tiers, tiers_from_choices
from webui.training_view import PLOTS, labeller_bars, loss_per_step, series_per_iteration


def test_series_take_the_last_record_of_each_iteration_and_leave_gaps_as_nan() -> None:
    records: list[dict[str, object]] = [
        {"iteration": 0, "reward_loss": 3.0, "phase": "training_reward"},
        {"iteration": 0, "reward_loss": 2.0},  # later record of the same iteration wins
        {"iteration": 1, "reward_loss": 1.0, "true_return": -40.0},
        {"iteration": 2, "true_return": -10.0, "lossy_flag": True},  # bools are not numbers
    ]
    x, losses = series_per_iteration(records, "loss")
    assert x.tolist() == [0.0, 1.0]
    assert losses == {"reward_loss": losses["reward_loss"]}
    assert losses["reward_loss"].tolist() == [2.0, 1.0]
    x, returns = series_per_iteration(records, "return")
    assert x.tolist() == [1.0, 2.0]
    assert returns["true_return"].tolist() == [-40.0, -10.0]


def test_series_line_up_on_shared_iterations() -> None:
    records = [{"iteration": 0, "a_loss": 1.0}, {"iteration": 1, "b_loss": 5.0}]
    x, series = series_per_iteration(records, "loss")
    assert x.tolist() == [0.0, 1.0]
    assert np.isnan(series["a_loss"][1]) and np.isnan(series["b_loss"][0])


def test_labeller_bars_scale_to_the_busiest_labeller() -> None:
    stats = LabellerStatsPublic(
        env="e",
        agreement=None,
        labellers=[
            LabellerStats(
                labeller="bo", answers=5, median_seconds=None, shared_pairs=0, agreement=None
            ),
            LabellerStats(
                labeller="al", answers=20, median_seconds=2.34, shared_pairs=0, agreement=None
            ),
        ],
    )
    lines = labeller_bars(stats, width=20).split("  \n")
    assert lines[0].startswith("`al` " + "█" * 20 + " **20**, median 2.3 s")
    assert lines[1].startswith("`bo` " + "█" * 5 + " **5**")


def test_tiers_round_trip_through_the_dropdown_choices() -> None:
    choices = {4: "2", 7: "1", 9: "unranked", 2: "1", 5: "4"}
    tiers = tiers_from_choices(choices)
    assert tiers == [[2, 7], [4], [5]]  # empty tier numbers are skipped, unranked left out
    assert choices_from_tiers(tiers, [2, 4, 5, 7, 9]) == {
        2: "1",
        4: "2",
        5: "3",
        7: "1",
        9: "unranked",
    }


# The history as the trainer daemon writes it: one record per iteration, and a thinned loss
# curve of per-step records after it.
DAEMON_HISTORY: list[dict[str, object]] = [
    {
        "iteration": 1,
        "reward_steps": 30,
        "true_return_mean": -1200.0,
        "feedback_preferences": 8,
        "feedback_equal": 1,
        "feedback_positive": 2,
        "feedback_negative": 0,
    },
    {"iteration": 1, "reward_step": 0, "reward_loss": 0.9},
    {"iteration": 1, "reward_step": 29, "reward_loss": 0.5},
    {
        "iteration": 2,
        "reward_steps": 10,
        "true_return_mean": -300.0,
        "feedback_preferences": 15,
        "feedback_equal": 2,
        "feedback_positive": 2,
        "feedback_negative": 1,
    },
    {"iteration": 2, "reward_step": 0, "reward_loss": 0.6},
    {"iteration": 2, "reward_step": 9, "reward_loss": 0.2},
]


def test_loss_steps_continue_across_iterations_one_series_each() -> None:
    x, series = loss_per_step(DAEMON_HISTORY)
    assert x.tolist() == [0.0, 29.0, 30.0, 39.0]  # iteration 2 starts after 1's 30 steps
    assert list(series) == ["iteration 1", "iteration 2"]
    assert (
        np.allclose(series["iteration 1"][:2], [0.9, 0.5])
        and np.isnan(series["iteration 1"][2:]).all()
    )
    assert (
        np.allclose(series["iteration 2"][2:], [0.6, 0.2])
        and np.isnan(series["iteration 2"][:2]).all()
    )


def test_feedback_and_return_plots_read_the_daemon_names() -> None:
    specs = {spec.key: spec for spec in PLOTS}
    x, feedback = specs["feedback"].series(DAEMON_HISTORY)
    assert x.tolist() == [1.0, 2.0]
    assert feedback["preferences (strict)"].tolist() == [8.0, 15.0]
    assert feedback["negative demos"].tolist() == [0.0, 1.0]
    x, returns = specs["return"].series(DAEMON_HISTORY)
    assert returns == {"mean per episode": returns["mean per episode"]}
    assert returns["mean per episode"].tolist() == [-1200.0, -300.0]
    assert all(spec.x_label and spec.y_label for spec in PLOTS)  # every axis says what it is


def test_the_disagreement_plot_takes_the_trainers_query_disagreement_only() -> None:
    spec = {spec.key: spec for spec in PLOTS}["disagreement"]
    records: list[dict[str, object]] = [
        {"iteration": 1, "query_disagreement": 0.04, "reward_loss_last": 0.3},
        {"iteration": 1, "reward_step": 3, "reward_loss": 0.2},
        {"iteration": 2, "query_disagreement": 0.01, "true_return_mean": -250.0},
    ]
    x, series = spec.series(records)
    assert x.tolist() == [1.0, 2.0]
    assert [values.tolist() for values in series.values()] == [[0.04, 0.01]]
    assert spec.series(records[1:2])[1] == {}  # a single model: no plot
