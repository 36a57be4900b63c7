"""The trainer package's subcommand ``leopard demos make``.

`register` adds one parser per command; each ``_add_*`` function below builds one, so a further
command is one more function called from `register`. Handlers import their heavy dependencies
(torch, SB3) only when they run.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from trainer.env_flags import ENV_HELP, add_env_flags


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this package's commands to the ``leopard`` command line."""
    _add_demos(subparsers)


# -- leopard demos make ---------------------------------------------------------------------


def _add_demos(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    demos = subparsers.add_parser("demos", help="make demonstrations from trained agents")
    commands = demos.add_subparsers(title="demos commands", metavar="COMMAND", required=True)
    make = commands.add_parser(
        "make",
        help="train agents on the true reward and write their ranked demonstrations",
        description=(
            "Train agents on the true reward (its negation for negative demonstrations), keep "
            "the best, and write the first N of their episodes (latest first, best agent "
            "first) as npz files with a ranking by true return (paper, Appendix B.2.2). "
            "Results are cached by env, polarity and seed under DIR/.cache."
        ),
    )
    make.add_argument("--env", required=True, help=ENV_HELP)
    make.add_argument("--polarity", required=True, choices=("positive", "negative"))
    make.add_argument("--n", type=int, required=True, help="number of demonstrations")
    make.add_argument("--out", required=True, help="output directory DIR")
    make.add_argument("--seed", type=int, default=0, help="seeds agents and envs (default 0)")
    make.add_argument(
        "--workers",
        type=int,
        default=len(os.sched_getaffinity(0)),
        help="agents trained in parallel processes (default: one per available core)",
    )
    table = make.add_argument_group("generation (defaults: the per-env table)")
    table.add_argument("--n-agents", type=int, default=None, help="agents trained")
    table.add_argument("--n-selected", type=int, default=None, help="best agents kept")
    table.add_argument("--training-steps", type=int, default=None, help="steps per agent")
    add_env_flags(make, task=False)
    make.set_defaults(handler=_run_demos_make)


def _run_demos_make(args: argparse.Namespace) -> int:
    from trainer.config import ConfigError
    from trainer.demos import DemoConfig, make_demonstrations
    from trainer.envs.resolve import EnvError, parse_kwargs, resolve_env

    overrides = {
        "n_agents": args.n_agents,
        "n_selected": args.n_selected,
        "training_steps": args.training_steps,
    }
    try:
        kwargs = parse_kwargs(args.env_kwargs)
        env = resolve_env(args.env, package=args.env_package, kwargs=kwargs, horizon=args.horizon)
        config = DemoConfig.paper(
            env,
            args.polarity,
            n_workers=args.workers,
            **{k: v for k, v in overrides.items() if v is not None},
        )
    except (EnvError, ConfigError) as error:
        print(f"leopard demos make: error: {error}", file=sys.stderr)
        return 2
    most = config.n_selected * config.keep_per_agent
    if not 1 <= args.n <= most:
        print(
            f"leopard demos make: error: --n {args.n}: the {config.n_selected} agents kept give "
            f"1 to {most} demonstrations ({config.keep_per_agent} episodes each at most)",
            file=sys.stderr,
        )
        return 2
    try:  # before any agent trains
        Path(args.out).mkdir(parents=True, exist_ok=True)
    except OSError as error:
        print(
            f"leopard demos make: error: --out {args.out} cannot be used as a directory "
            f"({error.strerror})",
            file=sys.stderr,
        )
        return 2
    demo_set = make_demonstrations(
        env, args.polarity, args.n, args.out, seed=args.seed, config=config
    )
    best = max(demo_set.returns)
    print(
        f"{len(demo_set.paths)} {args.polarity} demonstrations of {args.env} in "
        f"{demo_set.paths[0].parent} (best true return {best:.1f}, "
        f"{len(demo_set.tiers)} ranking tiers)"
    )
    return 0
