"""What the training view plots, computed from a run's metrics history."""

from __future__ import annotations

import numpy as np

from server.schemas import LabellerStats, LabellerStatsPublic
from webui.demos_view import choices_from_tiers, tiers_from_choices
from webui.training_view import disagreement_per_iteration, labeller_bars, series_per_iteration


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


def test_the_disagreement_plot_takes_the_trainers_query_disagreement_only() -> None:
    records: list[dict[str, object]] = [
        {"iteration": 1, "query_disagreement": 0.04, "reward_loss_last": 0.3},
        {"iteration": 1, "reward_step": 3, "reward_loss": 0.2},
        {"iteration": 2, "query_disagreement": 0.01, "true_return_mean": -250.0},
    ]
    x, series = disagreement_per_iteration(records)
    assert x.tolist() == [1.0, 2.0]
    assert list(series) == ["query_disagreement"]
    assert series["query_disagreement"].tolist() == [0.04, 0.01]
    assert disagreement_per_iteration(records[1:2])[1] == {}  # a single model: no plot
