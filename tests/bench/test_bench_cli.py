"""`leopard bench` end to end: real jobs of Algorithm 1 at a tiny budget, in worker processes.

The must-show CI test of the runner: 2 methods x 2 seeds on CliffWalking with 2 local workers;
every output exists, the table is recomputed from the per-job files, and a second run resumes
(runs nothing).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.bench.scripted_demos import scripted_job
from trainer.bench.presets import get_preset
from trainer.bench.report import sig3
from trainer.bench.runner import load_results, make_jobs, run_jobs

ENV = "leopard/CliffWalking-v0"


def _bench(out: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    command = [
        sys.executable,
        "-m",
        "leopard.cli",
        "bench",
        "--env",
        ENV,
        "--methods",
        "leopard-prefs,rlhf",
        "--seeds",
        "2",
        "--workers",
        "2",
        "--preset",
        "smoke",
        "--out",
        str(out),
        "--no-progress",
        *extra,
    ]
    return subprocess.run(command, capture_output=True, text=True, timeout=600, check=False)


def _cell(finals: list[float]) -> str:
    if len(finals) == 1:
        return f"{sig3(finals[0])} ± 0 (n=1)"
    stderr = np.std(finals, ddof=1) / np.sqrt(len(finals))
    return f"{sig3(float(np.mean(finals)))} ± {sig3(float(stderr))} (n={len(finals)})"


def test_bench_runs_every_job_and_tables_them_from_the_job_files(tmp_path: Path) -> None:
    out = tmp_path / "bench"
    first = _bench(out)
    assert first.returncode == 0, first.stderr
    paths = sorted(p.relative_to(out).as_posix() for p in (out / "jobs").rglob("*.json"))
    assert paths == [
        "jobs/leopard-prefs/seed0.json",
        "jobs/leopard-prefs/seed1.json",
        "jobs/rlhf/seed0.json",
        "jobs/rlhf/seed1.json",
    ]
    budget = get_preset(ENV, "smoke").budget
    results = load_results(out)
    for result in results:
        assert len(result["returns"]) == budget.iterations + 1
        assert all(np.isfinite(result["returns"]))
        assert [s["iteration"] for s in result["reward_model"]] == [1, 2]
        assert result["feedback"] == {"n_prefs": 8, "n_pos_demos": 0, "n_neg_demos": 0}
        assert result["reward_model"][-1]["feedback"]["preferences"] > 0
        assert result["wall_time_s"] > 0
    # The two seeds really differ (independent jobs, not one run copied).
    by = {(r["method"], r["seed"]): r["returns"] for r in results}
    assert by["rlhf", 0] != by["rlhf", 1]

    table = (out / "table.md").read_text()
    for method, label in (("leopard-prefs", "LEOPARD (ours)"), ("rlhf", "RLHF")):
        runs = [r["returns"] for r in results if r["method"] == method]
        # The paper's CliffWalking outlier rule, written out: below -3000 from iteration 2 on.
        finals = [run[-1] for run in runs if min(run[1:]) >= -3000]
        outliers = len(runs) - len(finals)
        cell = _cell(finals) if finals else "–"
        assert f"(`{method}`) | Dynamic | {outliers} of 2" in table
        lines = [line.replace("**", "") for line in table.splitlines()]  # bold marks the best
        assert f"| {label} | Dynamic | {cell} |" in lines, (cell, table)
    # Each seed's final return, read from its own job file.
    for method in ("leopard-prefs", "rlhf"):
        runs = sorted((r["seed"], r["returns"]) for r in results if r["method"] == method)
        cells = [
            f"{seed}: [{sig3(run[-1])}]" if min(run[1:]) < -3000 else f"{seed}: {sig3(run[-1])}"
            for seed, run in runs
        ]
        assert f"| `{method}` | {', '.join(cells)} |" in table.splitlines()
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 * (budget.iterations + 1)
    assert (out / "CliffWalking-v0_prefs.png").stat().st_size > 1000
    assert (out / "CliffWalking-v0_mix.png").exists()
    assert "bench --env leopard/CliffWalking-v0" in (out / "command.txt").read_text()

    # Resume: everything is finished, so nothing runs and no job file is rewritten.
    stamps = {p: p.stat().st_mtime_ns for p in (out / "jobs").rglob("*.json")}
    again = _bench(out)
    assert again.returncode == 0, again.stderr
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_demonstration_methods_run_through_the_loop(tmp_path: Path) -> None:
    budget = get_preset(ENV, "smoke").budget
    methods = ["leopard-prefs-pos", "deepirl-rlhf-e1", "ailp"]
    run_jobs(make_jobs(ENV, methods, 1, budget), tmp_path, job_fn=scripted_job, progress=False)
    results = {r["method"]: r for r in load_results(tmp_path)}
    assert sorted(results) == sorted(methods)
    for result in results.values():
        assert result["feedback"] == {"n_prefs": 4, "n_pos_demos": 1, "n_neg_demos": 0}
        assert all(s["steps"] > 0 for s in result["reward_model"])
    # DeepIRL then RLHF: iteration 1 trains fixed epochs of DeepIRL, iteration 2 of RLHF.
    stats = results["deepirl-rlhf-e1"]["reward_model"]
    assert [s["stop_reason"] for s in stats] == ["max_epochs", "max_epochs"]
    assert results["leopard-prefs-pos"]["reward_model"][0]["stop_reason"] == "converged"
    # Only the loss differs: every method records the same reward-training settings, with
    # CliffWalking's split demonstration order (the paper's footnote).
    settings = [result["reward_training"] for result in results.values()]
    assert all(s == settings[0] for s in settings)
    assert settings[0]["split_demonstrations"] is True
    # Every job records what it ran on, as the worker process saw it.
    record = results["ailp"]["provenance"]
    assert record["versions"]["torch"] == torch.__version__
    assert record["versions"]["numpy"] == np.__version__
    assert record["versions"]["stable-baselines3"] and record["versions"]["gymnasium"]
    assert record["threads"]["torch_intra_op"] == 1  # jobs run single-threaded


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--methods", "leopard-everything"], "unknown method 'leopard-everything'"),
        (["--iterations", "0"], "budget: iterations: Input should be greater than or equal to 1"),
        (
            ["--reward-training", "beta_demonstrations=-1"],
            "--reward-training: beta_demonstrations: Input should be greater than 0",
        ),
    ],
)
def test_bad_arguments_are_clear_cli_errors(tmp_path: Path, flags: list[str], message: str) -> None:
    command = [sys.executable, "-m", "leopard.cli", "bench", "--env", ENV, "--out", str(tmp_path)]
    done = subprocess.run(command + flags, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2
    assert message in done.stderr
    assert not (tmp_path / "jobs").exists()


def test_an_output_directory_that_is_a_file_is_a_clear_cli_error(tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    command = [sys.executable, "-m", "leopard.cli", "bench", "--env", ENV, "--out", str(blocker)]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 2
    assert done.stderr.strip() == (
        f"leopard bench: --out {blocker} cannot be used as a directory to write in (File exists)"
    )


def test_true_reward_reference_shares_the_random_rollouts_and_takes_no_feedback(
    tmp_path: Path,
) -> None:
    budget = get_preset(ENV, "smoke").budget
    jobs = make_jobs(ENV, ["true-reward", "leopard-prefs"], 1, budget)
    run_jobs(jobs, tmp_path, job_fn=scripted_job, progress=False)
    results = {r["method"]: r for r in load_results(tmp_path)}
    reference, leopard = results["true-reward"], results["leopard-prefs"]
    assert len(reference["returns"]) == budget.iterations + 1
    assert all(np.isfinite(reference["returns"]))
    # Iteration 0 is the same random rollouts for every method of a seed.
    assert reference["returns"][0] == leopard["returns"][0]
    assert reference["returns"][1:] != leopard["returns"][1:]
    assert reference["reward_model"] == [] and reference["reward_training"] is None
    assert reference["feedback"] == {"n_prefs": 0, "n_pos_demos": 0, "n_neg_demos": 0}


def test_reward_training_overrides_reach_the_job_and_its_file(tmp_path: Path) -> None:
    budget = get_preset(ENV, "smoke").budget
    beta = (("beta_demonstrations", 0.5),)
    jobs = make_jobs(ENV, ["leopard-pos"], 1, budget, reward_training_overrides=beta)
    run_jobs(jobs, tmp_path, job_fn=scripted_job, progress=False)
    (result,) = load_results(tmp_path)
    assert result["reward_training_overrides"] == {"beta_demonstrations": 0.5}
    assert result["reward_training"]["beta_demonstrations"] == 0.5
    assert result["reward_training"]["split_demonstrations"] is True  # the env's own stays
