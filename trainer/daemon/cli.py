"""``leopard trainer``: the trainer daemon's command line.

Everything beyond argparse is imported only when the command runs, so ``leopard --help`` stays
instant.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    """Add the ``trainer`` subcommand."""
    parser = subparsers.add_parser(
        "trainer",
        help="run the trainer daemon: learn a reward from the server's feedback, train the agent",
        description=(
            "Run LEOPARD against a feedback server: roll out the agent, upload trajectories, "
            "create queries, wait for answers, train the reward model and the agent, repeat. "
            "Checkpoints every iteration in the run directory and resumes from the latest one."
        ),
    )
    parser.add_argument(
        "--server", required=True, help="server base URL, e.g. http://127.0.0.1:8000"
    )
    parser.add_argument(
        "--token",
        default=os.environ.get("LEOPARD_TOKEN"),
        help="trainer or admin token (default: $LEOPARD_TOKEN)",
    )
    parser.add_argument("--env", required=True, help="leopard env id, e.g. leopard/CliffWalking-v0")
    parser.add_argument("--run", help="run name (default: <env>-s<seed>)")
    parser.add_argument("--config", type=Path, help="TOML or YAML config file")
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=Path("leopard-data"),
        help="holds runs/<run>/ (default: %(default)s)",
    )
    parser.add_argument(
        "--no-register",
        dest="register",
        action="store_false",
        help="fail if the env is not registered on the server instead of registering it",
    )
    parser.add_argument(
        "--no-progress", dest="progress", action="store_false", help="no terminal bar"
    )
    budget = parser.add_argument_group("budget (override the config file)")
    budget.add_argument("--seed", type=int)
    budget.add_argument("--iterations", type=int, help="n_iters of Algorithm 1")
    budget.add_argument("--rollout-steps", type=int, help="total rollout steps over all iterations")
    budget.add_argument("--queries-per-iteration", type=int)
    budget.add_argument("--fragment-length", type=int)
    budget.add_argument("--wait-mode", choices=("answers", "schedule"))
    budget.add_argument("--min-answers", type=int, help="K: new answers to wait for per iteration")
    budget.add_argument(
        "--interval", type=float, dest="interval_seconds", help="schedule period (s)"
    )
    budget.add_argument(
        "--poll", type=float, dest="poll_seconds", help="seconds between feed polls"
    )
    parser.set_defaults(handler=_run)


_OVERRIDES = (
    "seed",
    "iterations",
    "rollout_steps",
    "queries_per_iteration",
    "fragment_length",
    "wait_mode",
    "min_answers",
    "interval_seconds",
    "poll_seconds",
)


def _run(args: argparse.Namespace) -> int:
    from trainer.daemon.startup import DaemonOptions, main

    options = DaemonOptions(
        server=args.server,
        token=args.token,
        env=args.env,
        run=args.run,
        config_path=args.config,
        data_dir=args.data_dir,
        register=args.register,
        progress=args.progress,
        overrides={name: getattr(args, name) for name in _OVERRIDES},
    )
    return main(options)
