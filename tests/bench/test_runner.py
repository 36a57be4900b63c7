"""The runner's machinery: parallel jobs, resumption, Ray, and reports built from job files."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
import ray

from tests.bench.tiny_job import MARKER_DIR_ENV, tiny_job
from trainer.bench.presets import get_preset
from trainer.bench.report import summarise, table_markdown, write_report
from trainer.bench.runner import Job, load_results, make_jobs, pending_jobs, run_jobs

ENV = "leopard/CliffWalking-v0"
BUDGET = get_preset(ENV, "smoke").budget


@pytest.fixture()
def markers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    marker_dir = tmp_path / "markers"
    marker_dir.mkdir()
    monkeypatch.setenv(MARKER_DIR_ENV, str(marker_dir))
    return marker_dir


def test_two_workers_run_every_job_in_separate_processes(tmp_path: Path, markers: Path) -> None:
    jobs = make_jobs(ENV, ["leopard-prefs-pos", "deepirl-e1"], 2, BUDGET)
    written = run_jobs(jobs, tmp_path / "out", job_fn=tiny_job, workers=2, progress=False)
    assert sorted(p.relative_to(tmp_path / "out").as_posix() for p in written) == [
        "jobs/deepirl-e1/seed0.json",
        "jobs/deepirl-e1/seed1.json",
        "jobs/leopard-prefs-pos/seed0.json",
        "jobs/leopard-prefs-pos/seed1.json",
    ]
    pids = {name.split("-")[-1] for name in os.listdir(markers)}
    assert str(os.getpid()) not in pids  # ran in worker processes, not here
    result = json.loads((tmp_path / "out/jobs/deepirl-e1/seed1.json").read_text())
    assert result["method"] == "deepirl-e1" and result["seed"] == 1
    assert result["budget"]["iterations"] == BUDGET.iterations
    assert result["returns"] == [1100.0, 1110.0, 1120.0]
    assert result["wall_time_s"] >= 0.0


def test_finished_jobs_are_not_rerun(tmp_path: Path, markers: Path) -> None:
    out = tmp_path / "out"
    run_jobs(make_jobs(ENV, ["rlhf"], 1, BUDGET), out, job_fn=tiny_job, progress=False)
    assert len(os.listdir(markers)) == 1
    for marker in markers.iterdir():
        marker.unlink()
    # A sweep grown to 3 seeds reruns only the two new ones; a stale partial file is ignored.
    (out / "jobs/rlhf/seed2.json.partial").write_text("{")
    written = run_jobs(make_jobs(ENV, ["rlhf"], 3, BUDGET), out, job_fn=tiny_job, progress=False)
    assert sorted(p.name for p in written) == ["seed1.json", "seed2.json"]
    assert sorted(m.split("-")[1] for m in os.listdir(markers)) == ["1", "2"]
    assert len(load_results(out)) == 3


def test_table_is_computed_from_the_job_files(tmp_path: Path) -> None:
    out = tmp_path / "out"
    run_jobs(
        make_jobs(ENV, ["leopard-prefs-pos", "deepirl-rlhf-e2"], 2, BUDGET),
        out,
        job_fn=tiny_job,
        progress=False,
    )
    # Edit one finished job by hand: the table must follow the file, not the job function.
    path = out / "jobs/leopard-prefs-pos/seed1.json"
    result = json.loads(path.read_text())
    result["returns"][-1] = 60.0
    path.write_text(json.dumps(result))
    paths = write_report(load_results(out), out)
    table = paths["table"].read_text()
    # leopard finals are 20 (seed 0) and 60 (edited): mean 40, stderr sd/sqrt(2) = 20.
    assert "| LEOPARD (ours) | Dynamic | 40.0 ± 20.0 (n=2) |" in table
    # deepirl-rlhf finals 1020 and 1120: mean 1070 (best in section, bold), stderr 50.
    assert "| DeepIRL then RLHF | 2 | **1070** ± 50.0 (n=2) |" in table
    rows = paths["csv"].read_text().splitlines()
    assert rows[0].startswith("env_id,method,seed,iteration,ground_truth_return")
    assert len(rows) == 1 + 4 * (BUDGET.iterations + 1)


def test_cliffwalking_outliers_are_left_out_and_counted(tmp_path: Path) -> None:
    out = tmp_path / "out"
    jobs = make_jobs(ENV, ["leopard-pos"], 3, BUDGET)
    run_jobs(jobs, out, job_fn=tiny_job, progress=False)
    # Seed 0 dips below -3000 on its second iteration (an outlier); seed 1 only on its first
    # (the random rollouts, which the rule ignores).
    for seed, returns in ((0, [0.0, -3500.0, 10.0]), (1, [-5000.0, 0.0, 30.0])):
        path = out / f"jobs/leopard-pos/seed{seed}.json"
        result = json.loads(path.read_text())
        result["returns"] = returns
        path.write_text(json.dumps(result))
    summary = summarise(load_results(out))[ENV, "leopard-pos"]
    assert summary.outliers == 1
    assert sorted(summary.finals) == [30.0, 220.0]
    table = table_markdown({(ENV, "leopard-pos"): summary})
    assert "| Positive demonstrations (`leopard-pos`) | Dynamic | 1 of 3 (33%) |" in table


def test_ray_backend_runs_jobs_on_a_local_instance(tmp_path: Path) -> None:
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        jobs = [Job(ENV, "ailp", seed, BUDGET) for seed in (0, 1)]
        written = run_jobs(jobs, tmp_path, job_fn=tiny_job, ray_address="auto", progress=False)
    finally:
        ray.shutdown()
    assert sorted(p.name for p in written) == ["seed0.json", "seed1.json"]
    assert [r["returns"][-1] for r in load_results(tmp_path)] == [20.0, 120.0]


def test_a_failed_job_is_reported_and_retried_without_stopping_the_sweep(
    tmp_path: Path, markers: Path
) -> None:
    jobs = make_jobs(ENV, ["ailp-e8", "ailp-e4"], 1, BUDGET)
    written = run_jobs(jobs, tmp_path, job_fn=tiny_job, progress=False)
    assert sorted(p.name for p in written) == ["seed0.error.txt", "seed0.json"]
    error = (tmp_path / "jobs/ailp-e8/seed0.error.txt").read_text()
    assert "RuntimeError: tiny job for seed 0 diverged" in error
    assert [r["method"] for r in load_results(tmp_path)] == ["ailp-e4"]
    # The failed job is not finished: the next run tries it again (and only it).
    again = run_jobs(jobs, tmp_path, job_fn=tiny_job, progress=False)
    assert [p.parent.name for p in again] == ["ailp-e8"]


def test_bad_sweeps_fail_with_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown method 'leopard-everything'"):
        make_jobs(ENV, ["leopard-everything"], 2, BUDGET)
    with pytest.raises(ValueError, match="workers must be >= 1"):
        run_jobs([], tmp_path, job_fn=tiny_job, workers=0)
    with pytest.raises(ValueError, match="no finished jobs"):
        write_report([], tmp_path)


def test_a_finished_job_with_other_settings_stops_the_sweep(tmp_path: Path, markers: Path) -> None:
    run_jobs(make_jobs(ENV, ["leopard-pos"], 2, BUDGET), tmp_path, job_fn=tiny_job, progress=False)
    path = tmp_path / "jobs/leopard-pos/seed0.json"
    finished = json.loads(path.read_text())
    finished["reward_training"] = {"beta_demonstrations": 0.1}
    path.write_text(json.dumps(finished))
    for marker in markers.iterdir():
        marker.unlink()

    longer = BUDGET.model_copy(update={"iterations": BUDGET.iterations + 1})
    with pytest.raises(ValueError, match=r"seed0.json ran with other settings \(budget"):
        run_jobs(make_jobs(ENV, ["leopard-pos"], 3, longer), tmp_path, job_fn=tiny_job)
    beta_one = (("beta_demonstrations", 1.0),)
    with pytest.raises(ValueError, match=r"beta_demonstrations=0\.1, this sweep's 1\.0"):
        pending_jobs(
            make_jobs(ENV, ["leopard-pos"], 3, BUDGET, reward_training_overrides=beta_one), tmp_path
        )
    assert not any(markers.iterdir())  # nothing ran
    # The value it ran with, or a setting it does not record, resumes as usual.
    same = make_jobs(
        ENV, ["leopard-pos"], 3, BUDGET, reward_training_overrides=(("beta_demonstrations", 0.1),)
    )
    assert [job.seed for job in pending_jobs(same, tmp_path)] == [2]
    other = make_jobs(ENV, ["leopard-pos"], 2, BUDGET, reward_training_overrides=(("patience", 5),))
    assert pending_jobs(other, tmp_path) == []


def test_the_true_reward_reference_gets_its_own_unbolded_section(tmp_path: Path) -> None:
    jobs = make_jobs(ENV, ["true-reward", "leopard-pos", "deepirl-e2"], 1, BUDGET)
    run_jobs(jobs, tmp_path, job_fn=tiny_job, progress=False)
    table = write_report(load_results(tmp_path), tmp_path)["table"].read_text()
    reference, rest = table.split("## LEOPARD against baselines")
    assert "## Reference: RL on the true reward" in reference
    assert "| RL on the true reward | no reward model | 20.0 ± 0 (n=1) |" in reference
    assert "true reward" not in rest.split("## Outliers")[0]  # not a row of Tables 2-3
    assert "| DeepIRL | 2 | **1020** ± 0 (n=1) |" in rest  # the best of two rows is bold


def test_settings_added_since_a_job_finished_do_not_stop_its_sweep() -> None:
    from trainer.bench.runner import settings_conflicts
    from trainer.envs.defaults import DemoDefaults

    table = DemoDefaults(n_selected=4, n_agents=6, training_steps=1000)
    job = Job(ENV, "leopard-pos", 0, BUDGET, demonstrators=(("positive", table.model_dump()),))
    older = {"n_selected": 4, "n_agents": 6, "training_steps": 1000, "agent": {}}
    finished = {"budget": BUDGET.model_dump(), "demonstrators": {"positive": older}}
    assert settings_conflicts(job, finished) == []
    finished["demonstrators"] = {"positive": older | {"n_selected": 2, "n_agents": 6}}
    assert [c.split(" ")[0] for c in settings_conflicts(job, finished)] == ["demonstrators"]


def test_the_active_query_section_and_figure_need_an_active_query_method(tmp_path: Path) -> None:
    from trainer.bench.figures import write_figures

    def report() -> tuple[str, list[Path]]:
        results = load_results(tmp_path)
        figures = write_figures(summarise(results), tmp_path)
        return write_report(results, tmp_path)["table"].read_text(), figures

    run_jobs(
        make_jobs(ENV, ["leopard-prefs-pos"], 1, BUDGET), tmp_path, job_fn=tiny_job, progress=False
    )
    table, figures = report()
    assert "Active query selection" not in table
    assert not [path for path in figures if "active_queries" in path.name]
    jobs = make_jobs(ENV, ["leopard-prefs-pos-uniform"], 1, BUDGET)
    run_jobs(jobs, tmp_path, job_fn=tiny_job, progress=False)
    table, figures = report()
    active = table.split("## Active query selection")[1].split("##")[0]
    rows = [line for line in active.splitlines() if line.startswith("| Preferences")]
    assert len(rows) == 2 and "uniform queries" in rows[1]  # beside the single model
    assert [path for path in figures if "active_queries" in path.name]


def test_the_outgrown_demos_figure_needs_the_remedy_and_names_each_feedback_mix(
    tmp_path: Path,
) -> None:
    from trainer.bench.figures import plot_group, write_figures

    plain = ["leopard-prefs-pos", "leopard-pos"]
    run_jobs(make_jobs(ENV, plain, 1, BUDGET), tmp_path, job_fn=tiny_job, progress=False)
    figures = write_figures(summarise(load_results(tmp_path)), tmp_path)
    assert not [path for path in figures if "outgrown_demos" in path.name]
    early = ["leopard-prefs-pos-early", "leopard-pos-early"]
    run_jobs(make_jobs(ENV, early, 1, BUDGET), tmp_path, job_fn=tiny_job, progress=False)
    summaries = summarise(load_results(tmp_path))
    figures = write_figures(summaries, tmp_path)
    assert [path.name for path in figures if "outgrown_demos" in path.name] == [
        "CliffWalking-v0_outgrown_demos.png"
    ]
    by_method = {method: summary for (_, method), summary in summaries.items()}
    labels = plot_group(
        [*early, *plain], by_method, tmp_path / "check.png", title="t", pick_best=False
    )
    assert len(set(labels)) == 4  # the two remedies differ by their feedback in the legend


def test_a_sweep_of_active_query_methods_alone_has_no_empty_baselines_heading(
    tmp_path: Path,
) -> None:
    jobs = make_jobs(ENV, ["leopard-prefs-uniform"], 1, BUDGET)
    run_jobs(jobs, tmp_path, job_fn=tiny_job, progress=False)
    table = write_report(load_results(tmp_path), tmp_path)["table"].read_text()
    assert "## Active query selection" in table
    assert "paper Table 2" not in table
