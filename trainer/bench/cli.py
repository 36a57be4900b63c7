"""``leopard bench``: run a benchmark sweep and write its tables and figures."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trainer.env_flags import ENV_HELP, add_env_flags

if TYPE_CHECKING:
    from trainer.bench.runner import Job

# The budget settings a flag may override, each flag named after its `Budget` field.
BUDGET_FLAGS = ("rollout_steps", "iterations", "fragment_length", "max_prefs", "max_demos")


def register(subparsers: Any) -> None:
    """Add the ``bench`` command to the ``leopard`` CLI."""
    parser = subparsers.add_parser(
        "bench",
        help="run (method, seed) jobs with the synthetic oracle; write table.md and figures",
        description=(
            "Run every (method, seed) as an independent, resumable job (finished jobs are "
            "skipped), then write results.csv, table.md and PNG figures into --out."
        ),
    )
    parser.add_argument("--env", required=True, help=ENV_HELP)
    parser.add_argument(
        "--methods",
        default="leopard-prefs-pos",
        help="comma-separated method names (see trainer.bench.methods)",
    )
    parser.add_argument(
        "--seeds", type=int, default=None, help="number of seeds (default: the preset's)"
    )
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="seeds run FIRST .. FIRST + SEEDS - 1 (default 0; e.g. 16 for held-out seeds)",
    )
    parser.add_argument("--workers", type=int, default=1, help="local worker processes")
    parser.add_argument(
        "--device", default="cpu", help="torch device of every job's reward model and agent"
    )
    parser.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="run on Ray: a cluster address, 'auto', or 'local'",
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--preset",
        default=None,
        help=(
            "paper (default) | paper-literal | imperfect-demos | reduced | smoke | cpu; "
            "inferred for other envs"
        ),
    )
    parser.add_argument(
        "--demos",
        type=Path,
        default=None,
        help="demonstration cache (trainer.demos layout; default OUT/demos), "
        "generated before the jobs start if missing",
    )
    budget = parser.add_argument_group("budget overrides (default: the preset's)")
    for name in BUDGET_FLAGS:
        budget.add_argument(f"--{name.replace('_', '-')}", type=int)
    parser.add_argument(
        "--reward-training",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="override one of the env's reward-training settings (trainer.config."
        "RewardTrainingConfig), e.g. beta_demonstrations=1; repeatable. Finished jobs in --out "
        "that ran with another value stop the sweep",
    )
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="only rebuild the tables and figures from finished jobs",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_env_flags(parser, task=False)
    parser.set_defaults(handler=_run)


def sweep_jobs(args: argparse.Namespace, out: Path) -> list[Job]:
    """The sweep's jobs: the preset's budget, env variant, reward-training settings and
    demonstrators, under the command line's overrides.

    Raises:
        ValueError: naming a bad argument.
    """
    from trainer.bench.methods import parse_methods
    from trainer.bench.presets import bench_reward_training, with_overrides
    from trainer.bench.runner import make_jobs
    from trainer.config import parse_assignments

    env, preset = sweep_preset(args)
    budget = with_overrides(preset.budget, **{name: getattr(args, name) for name in BUDGET_FLAGS})
    methods = [m.name for m in parse_methods(args.methods)]
    flags = parse_assignments(args.reward_training, flag="--reward-training")
    bench_reward_training(env.id, preset.reward_training | flags)  # rejects bad values now
    return make_jobs(
        env.id,
        methods,
        args.seeds or preset.seeds,
        budget,
        first_seed=args.first_seed,
        demos_dir=str(args.demos or out / "demos"),
        device=args.device,
        **preset.job_settings(env, flags),
    )


def sweep_preset(args: argparse.Namespace) -> tuple[Any, Any]:
    """The env (`EnvRef`) and the preset: a paper env's named preset, or the ``inferred`` one
    of any other env (made once here, so a bad ``--env`` is one line).

    Raises:
        ValueError: naming a bad argument.
    """
    from trainer.bench.presets import INFERRED, get_preset, inferred_preset
    from trainer.envs.defaults import ENV_DEFAULTS
    from trainer.envs.ref import EnvRef
    from trainer.envs.resolve import parse_kwargs, resolve_env

    if args.env in ENV_DEFAULTS and not (args.env_package or args.env_kwargs or args.horizon):
        preset = get_preset(args.env, args.preset or "paper")
        return EnvRef(args.env, preset.env_kwargs), preset
    kwargs = parse_kwargs(args.env_kwargs)
    env = resolve_env(args.env, package=args.env_package, kwargs=kwargs, horizon=args.horizon)
    if args.env in ENV_DEFAULTS:
        raise ValueError(f"{args.env} takes its presets' settings; leave out --env-kwargs")
    if args.preset not in (None, INFERRED):
        raise ValueError(f"{env.id} is not one of the paper's envs: its only preset is {INFERRED}")
    return env, inferred_preset(env)


def _run(args: argparse.Namespace) -> int:
    from trainer.bench.runner import load_results, pending_jobs, run_jobs

    out: Path = args.out.resolve()
    failed: list[Path] = []
    if not args.report_only:
        try:
            jobs = sweep_jobs(args, out)
            pending_jobs(jobs, out)  # settings conflicts, before any demonstrator trains
        except ValueError as error:
            print(f"leopard bench: {error}", file=sys.stderr)
            return 2
        try:
            out.mkdir(parents=True, exist_ok=True)
            with (out / "command.txt").open("a") as handle:
                handle.write("leopard " + shlex.join(sys.argv[1:]) + "\n")
        except OSError as error:
            print(
                f"leopard bench: --out {out} cannot be used as a directory to write in "
                f"({error.strerror})",
                file=sys.stderr,
            )
            return 2
        # Heavy (torch, SB3) and only needed once the arguments are known to be good.
        from trainer.bench.job import prepare_demonstrations, run_job

        prepare_demonstrations(jobs, workers=args.workers)
        written = run_jobs(
            jobs,
            out,
            job_fn=run_job,
            workers=args.workers,
            ray_address=args.ray,
            progress=not args.no_progress,
        )
        failed = [path for path in written if path.name.endswith(".error.txt")]
        for path in failed:
            print(f"leopard bench: job failed, traceback in {path}", file=sys.stderr)
    results = load_results(out)
    if not results:
        print(f"leopard bench: no finished jobs under {out}", file=sys.stderr)
        return 1
    from trainer.bench.figures import write_figures
    from trainer.bench.report import summarise, write_report

    paths = write_report(results, out)
    figures = write_figures(summarise(results), out)
    print(f"{len(results)} jobs; wrote {paths['table']}, {paths['csv']} and {len(figures)} figures")
    return 1 if failed else 0
