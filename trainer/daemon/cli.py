"""``leopard trainer``: the trainer daemon's command line.

Everything beyond argparse is imported only when the command runs, so ``leopard --help`` stays
instant.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path
from typing import Any

from trainer.env_flags import ENV_HELP, add_env_flags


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
    parser.add_argument("--env", required=True, help=ENV_HELP)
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
    add_setting_flags(parser)
    add_env_flags(parser)
    parser.set_defaults(handler=_run)


# Every flag of the settings group, by its config key (``wait_<key>`` sets ``[wait] <key>``).
SETTING_FLAGS = (
    "seed",
    "iterations",
    "rollout_steps",
    "queries_per_iteration",
    "fragment_length",
    "newest_fraction",
    "query_selection",
    "rare_fraction",
    "candidate_factor",
    "n_envs",
    "early_end",
    "agent_reward_std",
    "exploration_bonus",
    "exploration_decay",
    "first_phase",
    "device",
    "wait_mode",
    "wait_min_answers",
    "wait_interval_seconds",
    "wait_poll_seconds",
    "wait_server_seconds",
)


def add_setting_flags(parser: argparse.ArgumentParser) -> None:
    """The `SETTING_FLAGS` (``leopard up`` passes the same ones on to the trainer)."""
    settings = parser.add_argument_group(
        "settings (each flag sets the config file's key of the same name, over the file)"
    )
    settings.add_argument("--seed", type=int)
    settings.add_argument("--iterations", type=int, help="n_iters of Algorithm 1")
    settings.add_argument("--rollout-steps", type=int, help="env steps over all iterations")
    settings.add_argument("--queries-per-iteration", type=int)
    settings.add_argument("--fragment-length", type=int)
    settings.add_argument("--newest-fraction", type=float, help="bias of queries to new rollouts")
    settings.add_argument(
        "--query-selection",
        choices=("newest", "uniform", "disagreement", "entropy", "rarity"),
        help="which pairs are asked (disagreement and rarity need [reward_model] "
        "ensemble_size >= 2)",
    )
    settings.add_argument(
        "--rare-fraction",
        type=float,
        help="share of the queries that rarity asks about the rarest fragments",
    )
    settings.add_argument(
        "--candidate-factor", type=int, help="candidates scored per query asked (scored selection)"
    )
    settings.add_argument("--n-envs", type=int, help="parallel environments")
    settings.add_argument(
        "--early-end",
        choices=("tail_reward", "absorb"),
        help="envs beyond the paper's that end before the horizon: end the agent's episode and "
        "pay the absorbed tail's learnt reward there (tail_reward), or step through the "
        "absorbing state (absorb)",
    )
    settings.add_argument(
        "--agent-reward-std",
        type=float,
        help="pay the agent the learnt reward rescaled to this per-step standard deviation "
        "over the newest rollouts (not the paper's; default: as it is)",
    )
    settings.add_argument(
        "--exploration-bonus",
        type=float,
        help="pay the agent this many standard deviations of the ensemble's members on top of "
        "their mean in the first iteration (not the paper's; needs [reward_model] "
        "ensemble_size >= 2; default 0: none)",
    )
    settings.add_argument(
        "--exploration-decay", type=float, help="the bonus's factor per iteration (default 0.5)"
    )
    settings.add_argument(
        "--first-phase",
        choices=("random", "novelty"),
        help="the first rollout phase: random actions (the paper's), or the agent trained on "
        "a count-based novelty reward (PEBBLE's pre-training; Discrete observations only)",
    )
    settings.add_argument("--device", help="torch device of the reward model and agent")
    settings.add_argument("--wait-mode", choices=("answers", "schedule"), help="[wait] mode")
    settings.add_argument(
        "--wait-min-answers", type=int, help="[wait] min_answers: K new answers per iteration"
    )
    settings.add_argument(
        "--wait-interval-seconds", type=float, help="[wait] interval_seconds: schedule period"
    )
    settings.add_argument(
        "--wait-poll-seconds", type=float, help="[wait] poll_seconds: seconds between polls"
    )
    settings.add_argument(
        "--wait-server-seconds",
        type=float,
        help="[wait] server_seconds: start-up gives up on a server it never reached after this",
    )


def setting_arguments(args: argparse.Namespace) -> list[str]:
    """The setting flags given in ``args``, as command-line arguments again."""
    given = [(name, getattr(args, name)) for name in SETTING_FLAGS]
    return [
        part
        for name, value in given
        if value is not None
        for part in (f"--{name.replace('_', '-')}", str(value))
    ]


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
        flags={name: getattr(args, name) for name in SETTING_FLAGS},
        env_package=args.env_package,
        env_kwargs=args.env_kwargs,
        horizon=args.horizon,
        task=args.task,
    )
    code = main(options)
    # Everything is written (checkpoint, status, TensorBoard). Tearing down the interpreter
    # with torch and SB3 loaded takes seconds on a busy machine, and a stop must be quick.
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
