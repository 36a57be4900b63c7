"""The ``paper-literal`` preset follows the paper's text: one beta, a leavable goal, and
demonstrators trained by the paper's procedure, all recorded in its jobs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from leopard.cli import build_parser
from oracle.ground_truth import preference_rewards_for
from tests.support.cliff_walks import CLIFF, DOWN, RIGHT, UP
from trainer.bench.cli import sweep_jobs
from trainer.bench.job import demo_config
from trainer.bench.presets import bench_reward_training, get_preset
from trainer.bench.runner import Job
from trainer.envs.cliff_walking import GOAL_CELL, START_CELL
from trainer.envs.defaults import env_defaults
from trainer.envs.ref import EnvRef
from trainer.types import Trajectory


def literal_jobs(tmp_path: Path, *extra: str, preset: str = "paper-literal") -> list[Job]:
    argv = ["bench", "--env", CLIFF, "--preset", preset, "--out", str(tmp_path)]
    args = build_parser().parse_args([*argv, "--methods", "leopard-all", *extra])
    return sweep_jobs(args, tmp_path)


def test_the_paper_literal_preset_differs_from_paper_only_where_the_text_speaks(
    tmp_path: Path,
) -> None:
    literal, paper = get_preset(CLIFF, "paper-literal"), get_preset(CLIFF, "paper")
    assert (literal.budget, literal.seeds) == (paper.budget, 16)
    jobs = literal_jobs(tmp_path)
    assert [job.seed for job in jobs] == list(range(16))
    job = jobs[0]
    # One beta = 1 for every feedback source; the paper's split demonstration order stays.
    training = bench_reward_training(job.env_id, dict(job.reward_training_overrides))
    assert (training.beta_demonstrations, training.beta_preferences) == (1.0, 1.0)
    assert training.split_demonstrations is True
    assert bench_reward_training(CLIFF, {}).beta_demonstrations == 0.1  # "paper" keeps ours
    # Demonstrators train for a run's budget (not "paper"'s 300k, chosen for optimal demos),
    # and the paper's n_selected picks the best of them.
    positive, negative = demo_config(job, "positive"), demo_config(job, "negative")
    assert (positive.n_selected, negative.n_selected) == (4, 8)
    assert positive.training_steps == negative.training_steps == paper.budget.rollout_steps
    assert env_defaults(CLIFF).demo_positive.training_steps == 300_000
    described = job.describe()
    assert described["env_kwargs"] == {"absorbing_goal": False}
    assert described["demonstrators"]["positive"]["n_selected"] == 4


def test_a_job_built_from_the_preset_is_the_bench_s_job(tmp_path: Path) -> None:
    # The diagnostics in benchmarks/ build their job from Preset.job_settings; it must carry
    # the literal beta, goal and demonstrators exactly as `leopard bench` does.
    flags = ["--reward-training", "convergence_window=4", "--demos", "pool", "--seeds", "1"]
    (bench_job,) = literal_jobs(tmp_path, *flags)
    preset = get_preset(CLIFF, "paper-literal")
    settings = preset.job_settings(EnvRef(CLIFF), {"convergence_window": 4})
    built = Job(CLIFF, "leopard-all", 0, preset.budget, demos_dir="pool", **settings)
    assert built == bench_job
    assert dict(built.reward_training_overrides)["beta_demonstrations"] == 1.0
    assert dict(built.env_kwargs) == {"absorbing_goal": False}


def test_the_paper_literal_goal_can_be_left_and_the_oracle_judges_it_so(tmp_path: Path) -> None:
    (job, *_) = literal_jobs(tmp_path, "--seeds", "1")
    env = job.env.make()
    env.reset(seed=0)
    path = [UP] + [RIGHT] * 11 + [DOWN, UP, DOWN]
    cells = [START_CELL] + [int(env.step(action)[0]) for action in path]
    assert cells[-3:] == [GOAL_CELL, 35, GOAL_CELL]  # left the goal and came back
    walk = Trajectory(np.array(cells), np.array(path), np.zeros(len(path)))
    shaped = preference_rewards_for(job.env)(walk)
    assert shaped[-2] < 5.0 and shaped[-1] == 5.0
    held_out = literal_jobs(tmp_path, "--seeds", "16", "--first-seed", "16")
    assert [j.seed for j in held_out] == list(range(16, 32))


def test_the_imperfect_demos_preset_is_paper_literal_with_worse_positive_demonstrators(
    tmp_path: Path,
) -> None:
    (job, *_) = literal_jobs(tmp_path, preset="imperfect-demos")
    (literal, *_) = literal_jobs(tmp_path)
    positive, literal_positive = demo_config(job, "positive"), demo_config(literal, "positive")
    assert positive.return_range == (300.0, 900.0)
    assert positive.training_steps < literal_positive.training_steps
    assert positive.n_selected == literal_positive.n_selected == 4
    assert demo_config(job, "negative") == demo_config(literal, "negative")
    training = bench_reward_training(job.env_id, dict(job.reward_training_overrides))
    assert (training.beta_demonstrations, training.beta_preferences) == (1.0, 1.0)
    assert job.describe()["env_kwargs"] == {"absorbing_goal": False}
    assert list(job.describe()["demonstrators"]["positive"]["return_range"]) == [300, 900]
