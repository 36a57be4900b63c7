"""Run every (method, seed) as an independent, resumable job, locally or on Ray.

A job's result is one JSON file, ``DIR/jobs/<method>/seed<k>.json``, written atomically by the
driver once the job returns; a job whose file exists is skipped, so an interrupted sweep resumes
where it stopped and a sweep may be spread over several sittings. A finished file that ran
under another budget, or with another value of a reward-training setting the sweep overrides,
stops the sweep with an error instead of being mixed into its tables. Jobs run in a local process
pool (``workers``) or as Ray tasks (``ray_address``); either way the job function returns a
plain dict and only the driver touches DIR, so Ray workers need no shared filesystem.
"""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from tqdm import tqdm

from trainer.bench.methods import get_method
from trainer.bench.presets import Budget
from trainer.envs.defaults import DemoDefaults
from trainer.envs.ref import EnvRef

JobFn = Callable[["Job"], dict[str, Any]]
JOBS_DIR = "jobs"


@dataclass(frozen=True)
class Job:
    """One (method, seed) run of one env under one budget.

    Attributes:
        demos_dir: where the job finds its demonstrations (`trainer.demos` cache layout).
        reward_training_overrides: ``(setting, value)`` overrides of the env's reward-training
            settings (`trainer.bench.presets.bench_reward_training`).
        env_kwargs: ``(name, value)`` keyword arguments of the env (a preset's variant).
        env_source: for an env beyond the paper's, where it comes from and its fixed horizon
            (the `EnvRef` fields ``entry_point``, ``package``, ``horizon``, ``render_path``).
        demonstrators: ``(polarity, settings)`` replacing the env's demonstrator table
            (`trainer.envs.defaults.DemoDefaults` fields) for that polarity.
        device: torch device of the reward model and the agent (recorded, not a setting a
            finished job must share: results agree only statistically across devices anyway).
    """

    env_id: str
    method: str
    seed: int
    budget: Budget
    demos_dir: str = "demos"
    reward_training_overrides: tuple[tuple[str, Any], ...] = ()
    env_kwargs: tuple[tuple[str, Any], ...] = ()
    env_source: tuple[tuple[str, Any], ...] = ()
    demonstrators: tuple[tuple[str, Any], ...] = ()
    device: str = "cpu"

    def __post_init__(self) -> None:
        get_method(self.method)  # fail at construction on an unknown method name
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")

    @property
    def env(self) -> EnvRef:
        """The env this job runs in."""
        if self.env_source:
            described = {"id": self.env_id, "kwargs": dict(self.env_kwargs)}
            return EnvRef.from_dict(described | dict(self.env_source))
        return EnvRef(self.env_id, dict(self.env_kwargs))

    def result_path(self, out_dir: Path) -> Path:
        """Where this job's JSON lives under the output directory."""
        return out_dir / JOBS_DIR / self.method / f"seed{self.seed}.json"

    def describe(self) -> dict[str, Any]:
        """The job's configuration as JSON-ready data (stored in its result file)."""
        # Only envs beyond the paper's have a source: results of the others read as before.
        source = {"env_source": dict(self.env_source)} if self.env_source else {}
        return source | {
            "env_id": self.env_id,
            "method": self.method,
            "seed": self.seed,
            "budget": self.budget.model_dump(),
            "reward_training_overrides": dict(self.reward_training_overrides),
            "env_kwargs": dict(self.env_kwargs),
            "demonstrators": dict(self.demonstrators),
            "device": self.device,
        }


def make_jobs(
    env_id: str,
    methods: Iterable[str],
    seeds: int,
    budget: Budget,
    *,
    first_seed: int = 0,
    **settings: Any,
) -> list[Job]:
    """Every (method, seed) pair for seeds ``first_seed .. first_seed + seeds - 1``, seeds
    outermost: a sweep stopped early has every method at the same number of seeds, which is
    what a comparison table needs. ``settings`` are `Job`'s other fields."""
    if seeds < 1:
        raise ValueError(f"seeds must be >= 1, got {seeds}")
    names = list(methods)
    return [
        Job(env_id, method, seed, budget, **settings)
        for seed in range(first_seed, first_seed + seeds)
        for method in names
    ]


def _normalised(name: str, recorded: Any) -> Any:
    """A recorded setting read back into its model, so settings added since (with their
    defaults) do not count as a difference."""
    recorded = recorded or {}
    if name == "budget":
        return Budget(**recorded)
    if name == "demonstrators":
        return {polarity: DemoDefaults(**table) for polarity, table in recorded.items()}
    return recorded


def settings_conflicts(job: Job, finished: Mapping[str, Any]) -> list[str]:
    """How a finished job file's settings differ from ``job``'s: its budget, env kwargs and
    demonstrators (a file without them ran with none), and each reward-training setting ``job``
    overrides (the file's ``reward_training`` records what it ran with; a method without a
    reward model records none)."""
    conflicts = []
    mine = job.describe()
    for name in ("budget", "env_kwargs", "demonstrators"):
        if _normalised(name, finished.get(name)) != _normalised(name, mine[name]):
            conflicts.append(f"{name} {finished.get(name) or {}}, this sweep's {mine[name]}")
    ran = finished.get("reward_training") or {}
    for key, value in job.reward_training_overrides:
        if key in ran and ran[key] != value:
            conflicts.append(f"{key}={ran[key]}, this sweep's {value}")
    return conflicts


def pending_jobs(jobs: Iterable[Job], out_dir: Path) -> list[Job]:
    """Jobs whose result file does not exist yet.

    Raises:
        ValueError: a finished file ran with other settings (`settings_conflicts`), so the
            sweep's tables would mix the two.
    """
    todo = []
    for job in jobs:
        path = job.result_path(out_dir)
        if not path.exists():
            todo.append(job)
            continue
        conflicts = settings_conflicts(job, json.loads(path.read_text()))
        if conflicts:
            raise ValueError(
                f"{path} ran with other settings ({'; '.join(conflicts)}); "
                "give this sweep its own --out"
            )
    return todo


def timed(job_fn: JobFn, job: Job) -> dict[str, Any]:
    """Run one job and wrap its result with the job's config and wall time.

    A job that raises returns ``{"error": traceback}`` instead, so one failed run (a diverged
    agent, a missing demonstration file) is reported without stopping the rest of the sweep.
    """
    started = time.perf_counter()
    try:
        result = job_fn(job)
    except Exception:
        return {"error": traceback.format_exc()}
    return {**job.describe(), **result, "wall_time_s": time.perf_counter() - started}


def write_result(job: Job, result: dict[str, Any], out_dir: Path) -> Path:
    """Write a job's JSON atomically, so a crash never leaves a half file that looks finished.

    A failed job's traceback goes to ``seed<k>.error.txt`` instead; it does not count as
    finished, so the next run of the sweep tries it again.
    """
    path = job.result_path(out_dir)
    path.parent.mkdir(parents=True, exist_ok=True)
    error_path = path.with_suffix(".error.txt")
    if "error" in result:
        error_path.write_text(result["error"])
        return error_path
    error_path.unlink(missing_ok=True)
    partial = path.with_suffix(".json.partial")
    partial.write_text(json.dumps(result, indent=1, sort_keys=True))
    os.replace(partial, path)
    return path


def _local(jobs: list[Job], job_fn: JobFn, workers: int) -> Iterator[tuple[Job, dict[str, Any]]]:
    if workers == 1:
        for job in jobs:
            yield job, timed(job_fn, job)
        return
    # spawn, not fork: torch and Box2D/MuJoCo state must not be shared with a forked parent.
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
        futures = {pool.submit(timed, job_fn, job): job for job in jobs}
        for future in as_completed(futures):
            yield futures[future], future.result()


def _ray(jobs: list[Job], job_fn: JobFn, address: str) -> Iterator[tuple[Job, dict[str, Any]]]:
    import ray  # lazily: only sweeps given --ray pay for importing it

    if not ray.is_initialized():
        ray.init(address=None if address == "local" else address)
    remote = ray.remote(num_cpus=1)(timed)
    refs = {remote.remote(job_fn, job): job for job in jobs}
    waiting = list(refs)
    while waiting:
        done, waiting = ray.wait(waiting, num_returns=1)
        yield refs[done[0]], ray.get(done[0])


def run_jobs(
    jobs: list[Job],
    out_dir: Path,
    *,
    job_fn: JobFn,
    workers: int = 1,
    ray_address: str | None = None,
    progress: bool = True,
) -> list[Path]:
    """Run every job whose result is missing and write each result as it arrives.

    Args:
        jobs: the sweep.
        out_dir: output directory; results go under ``out_dir/jobs``.
        job_fn: module-level function (picklable) running one job and returning its results.
        workers: local processes; 1 runs in this process.
        ray_address: run as Ray tasks instead: a cluster address, ``"auto"``, or ``"local"``
            to start a local instance. An already initialised Ray is used as it is.
        progress: show a tqdm bar over jobs.

    Returns:
        Result paths of the jobs run now (skipped jobs are not listed); a failed job's path is
        its ``.error.txt``.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    todo = pending_jobs(jobs, out_dir)
    stream = _ray(todo, job_fn, ray_address) if ray_address else _local(todo, job_fn, workers)
    written: list[Path] = []
    with tqdm(
        total=len(jobs), initial=len(jobs) - len(todo), unit="job", disable=not progress
    ) as bar:
        for job, result in stream:
            written.append(write_result(job, result, out_dir))
            status = "FAILED" if "error" in result else "done"
            bar.set_postfix_str(f"{job.method} seed {job.seed} {status}")
            bar.update()
    return written


def load_results(out_dir: Path) -> list[dict[str, Any]]:
    """Every finished job's JSON under ``out_dir/jobs``, in a stable order."""
    paths = sorted((out_dir / JOBS_DIR).glob("*/seed*.json"))
    return [json.loads(path.read_text()) for path in paths]
