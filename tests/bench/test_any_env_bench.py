"""``leopard bench`` on envs beyond the paper's: the ``inferred`` preset, jobs that remake the
same fixed-horizon env in any worker, and one line for what does not fit."""

from __future__ import annotations

from pathlib import Path

import pytest

from leopard.cli import build_parser
from trainer.bench.cli import sweep_jobs
from trainer.bench.job import run_job
from trainer.bench.runner import Job
from trainer.envs.resolve import EnvError

CLIFF = "leopard/CliffWalking-v0"


def jobs(tmp_path: Path, *argv: str) -> list[Job]:
    args = build_parser().parse_args(["bench", "--out", str(tmp_path), *argv])
    return sweep_jobs(args, tmp_path)


def test_cartpole_jobs_carry_its_inferred_budget_and_fixed_horizon(tmp_path: Path) -> None:
    sweep = jobs(tmp_path, "--env", "CartPole-v1", "--methods", "leopard-prefs,true-reward")
    assert len(sweep) == 2 * 4  # two methods, the inferred preset's 4 seeds
    job = sweep[0]
    assert job.budget.horizon == 500 and job.budget.fragment_length == 32
    assert job.budget.rollout_steps == 100_000  # RL Zoo's n_timesteps for CartPole-v1
    assert job.env.horizon == 500 and job.env.render_path == "replay"
    assert job.describe()["env_source"] == {"horizon": 500, "render_path": "replay"}
    instance = job.env.make()
    instance.reset(seed=0)
    steps = 0
    truncated = False
    while not truncated:
        *_, terminated, truncated, _ = instance.step(0)
        assert not terminated
        steps += 1
    assert steps == 500  # the env a worker makes keeps the fixed horizon


def test_a_paper_env_keeps_its_presets_and_its_result_format(tmp_path: Path) -> None:
    job = jobs(tmp_path, "--env", CLIFF, "--preset", "smoke")[0]
    assert "env_source" not in job.describe()
    assert not job.env.is_generic


def test_only_the_inferred_preset_applies_beyond_the_paper(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="its only preset is inferred"):
        jobs(tmp_path, "--env", "CartPole-v1", "--preset", "reduced")
    with pytest.raises(EnvError, match="unknown env 'CartPoel-v1'"):
        jobs(tmp_path, "--env", "CartPoel-v1")


def test_a_tiny_leopard_job_runs_in_an_env_beyond_the_paper(tmp_path: Path) -> None:
    (job,) = jobs(
        tmp_path, "--env", "examples.reach:ReachTarget", "--horizon", "20",
        "--methods", "leopard-prefs", "--seeds", "1", "--iterations", "1",
        "--rollout-steps", "200", "--max-prefs", "8", "--fragment-length", "5",
    )  # fmt: skip
    result = run_job(job)
    assert len(result["returns"]) == 2  # the random rollouts and one iteration
    assert result["feedback"]["n_prefs"] == 8
