"""Demonstrations: the paper's ordering and ranking, the cache, and CliffWalking's quality."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from server.arrays import validate_trajectory
from tests.support.demos import CLIFF, N_DEMOS, small_demo_config
from trainer.demos import (
    AgentRun,
    DemoConfig,
    DemoSet,
    interleave_latest_first,
    make_demonstrations,
    rank_by_return,
    select_pool,
)
from trainer.envs import array_spec
from trainer.envs.cliff_walking import GOAL_CELL, trajectory_rewards
from trainer.envs.ref import EnvRef
from trainer.types import Trajectory


def tagged(tag: float) -> Trajectory:
    """A one-step trajectory whose reward identifies it."""
    return Trajectory(np.zeros((2, 1)), np.zeros((1, 1)), np.array([tag]))


def test_episodes_interleave_latest_first_with_the_best_agent_first() -> None:
    runs = [
        AgentRun(seed=1, score=-5.0, latest=(tagged(13), tagged(12), tagged(11))),
        AgentRun(seed=2, score=7.0, latest=(tagged(23), tagged(22))),
        AgentRun(seed=3, score=1.0, latest=(tagged(33), tagged(32), tagged(31))),
    ]
    order = [t.true_return for t in interleave_latest_first(runs)]
    assert order == [23, 33, 13, 22, 32, 12, 31, 11]


def test_a_return_range_keeps_the_selected_agents_episodes_of_that_quality_in_order() -> None:
    runs = [
        AgentRun(seed=1, score=9.0, latest=(tagged(950), tagged(600), tagged(300))),
        AgentRun(seed=2, score=8.0, latest=(tagged(299), tagged(450))),
        AgentRun(seed=3, score=1.0, latest=(tagged(500),)),  # not among the best 2
    ]
    kept = [t.true_return for t in select_pool(runs, 2, (300.0, 900.0))]
    assert kept == [600, 450, 300]
    assert [t.true_return for t in select_pool(runs, 2)] == [950, 299, 600, 450, 300]


def test_rankings_put_higher_returns_first_and_tie_equal_ones() -> None:
    assert rank_by_return([3.0, 9.0, 3.0, -1.0]) == ((1,), (0, 2), (3,))


def true_returns(demo_set: DemoSet) -> list[float]:
    """Recomputed from the cells and actions, not read from the recorded rewards."""
    returns = []
    for index in range(len(demo_set.paths)):
        arrays = demo_set.arrays(index)
        true, _ = trajectory_rewards(arrays["observations"], arrays["actions"])
        returns.append(float(true.sum()))
    return returns


def test_cliff_walking_positive_demos_reach_the_goal_and_outscore_negative_ones(
    cliff_demos: dict[str, DemoSet],
) -> None:
    positive, negative = cliff_demos["positive"], cliff_demos["negative"]
    assert len(positive.paths) == len(negative.paths) == N_DEMOS
    for index in range(N_DEMOS):
        assert GOAL_CELL in positive.arrays(index)["observations"]
    assert min(true_returns(positive)) > max(true_returns(negative))


@pytest.mark.parametrize("polarity", ["positive", "negative"])
def test_rankings_agree_with_true_returns(cliff_demos: dict[str, DemoSet], polarity: str) -> None:
    demo_set = cliff_demos[polarity]
    returns = true_returns(demo_set)
    flat = [i for tier in demo_set.tiers for i in tier]
    assert sorted(flat) == list(range(N_DEMOS))
    for better, worse in zip(demo_set.tiers, demo_set.tiers[1:], strict=False):
        assert min(returns[i] for i in better) > max(returns[i] for i in worse)
    for tier in demo_set.tiers:
        assert len({returns[i] for i in tier}) == 1


def test_demo_files_are_in_the_servers_format(cliff_demos: dict[str, DemoSet]) -> None:
    spec = array_spec(EnvRef(CLIFF))
    for demo_set in cliff_demos.values():
        for index in range(len(demo_set.paths)):
            validate_trajectory(demo_set.arrays(index), spec)
        ranking = json.loads((demo_set.paths[0].parent / "ranking.json").read_text())
        assert ranking["files"] == [p.name for p in demo_set.paths]
        assert ranking["tiers"][0][0] == demo_set.paths[demo_set.tiers[0][0]].name


def test_a_second_call_reuses_the_cache(cliff_demos: dict[str, DemoSet], demo_dir: Path) -> None:
    (manifest,) = demo_dir.glob(".cache/CliffWalking-v0-positive-seed0-*/pool.json")
    before = manifest.stat().st_mtime_ns
    fewer = make_demonstrations(
        EnvRef(CLIFF), "positive", 3, demo_dir, seed=0, config=small_demo_config("positive")
    )
    assert manifest.stat().st_mtime_ns == before  # nothing was trained or rewritten
    original = cliff_demos["positive"]
    assert [p.read_bytes() for p in fewer.paths] == [
        (original.paths[0].parent / p.name).read_bytes() for p in fewer.paths
    ]
    # ... and the written selection was replaced by the smaller one.
    assert len(list(fewer.paths[0].parent.glob("demo-*.npz"))) == 3


def test_the_command_line_writes_a_selection_from_the_cache(demo_dir: Path) -> None:
    config = small_demo_config("negative")
    (manifest,) = demo_dir.glob(".cache/CliffWalking-v0-negative-seed0-*/pool.json")
    before = manifest.stat().st_mtime_ns
    command = [sys.executable, "-m", "leopard.cli", "demos", "make", "--env", CLIFF]
    command += ["--polarity", "negative", "--n", str(N_DEMOS), "--out", str(demo_dir)]
    command += ["--n-agents", str(config.n_agents), "--n-selected", str(config.n_selected)]
    command += ["--training-steps", str(config.training_steps)]
    result = subprocess.run(command, capture_output=True, text=True, check=False, timeout=120)
    assert result.returncode == 0, result.stderr
    assert f"{N_DEMOS} negative demonstrations of {CLIFF}" in result.stdout
    assert manifest.stat().st_mtime_ns == before


def test_asking_for_more_than_the_pool_holds_is_an_error(demo_dir: Path) -> None:
    with pytest.raises(ValueError, match="the pool holds"):
        make_demonstrations(
            EnvRef(CLIFF),
            "positive",
            10_000,
            demo_dir,
            seed=0,
            config=small_demo_config("positive"),
        )


@pytest.mark.parametrize(
    ("flags", "expected"),
    [
        (["--n", "0"], "--n 0: the {kept} agents kept give 1 to {most} demonstrations"),
        (["--n", "{too_many}"], "--n {too_many}: the {kept} agents kept give 1 to {most}"),
        (["--n", "1", "--out", "{file}"], "cannot be used as a directory (File exists)"),
    ],
)
def test_bad_demos_make_arguments_are_one_line_before_any_agent_trains(
    tmp_path: Path, flags: list[str], expected: str
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    paper = DemoConfig.paper(EnvRef(CLIFF), "positive")
    most = paper.n_selected * paper.keep_per_agent
    values = {"file": blocker, "kept": paper.n_selected, "most": most, "too_many": most + 1}
    out = tmp_path / "demos"
    command = [sys.executable, "-m", "leopard.cli", "demos", "make", "--env", CLIFF]
    command += ["--polarity", "positive", "--out", str(out)]
    command += [flag.format(**values) for flag in flags]
    result = subprocess.run(command, capture_output=True, text=True, check=False, timeout=120)
    assert result.returncode == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("leopard demos make: error: ") and expected.format(**values) in line
    assert not out.exists()  # nothing trained, nothing written
