"""The flags that name an env, shared by ``up``, ``trainer``, ``demos make`` and ``bench``.

``--env`` takes a leopard id, any registered gymnasium id, gymnasium's ``module:EnvId`` form or a
``package.module:ClassName`` entry point (`trainer.envs.resolve`). Only argparse here, so
``leopard --help`` stays instant.
"""

from __future__ import annotations

import argparse

ENV_HELP = (
    "a gymnasium id (leopard/CliffWalking-v0, CartPole-v1, ...), gymnasium's module:EnvId "
    "form, or package.module:ClassName"
)
ENV_FLAGS = ("env_package", "env_kwargs", "horizon", "task")


def add_env_flags(parser: argparse.ArgumentParser, *, task: bool = True) -> None:
    """``--env-package``, ``--env-kwargs``, ``--horizon`` (and ``--task``)."""
    group = parser.add_argument_group("environment")
    group.add_argument("--env-package", help="a module to import first, e.g. minigrid")
    group.add_argument(
        "--env-kwargs", help="keyword arguments for the env, as JSON: '{\"g\": 9.8}'"
    )
    group.add_argument(
        "--horizon",
        type=int,
        help="fixed episode length (default: the env's max_episode_steps; required without one)",
    )
    if task:
        group.add_argument("--task", help='what "better" means, shown to labellers above the clips')


def env_arguments(args: argparse.Namespace) -> list[str]:
    """The env flags given in ``args``, as command-line arguments again."""
    given = [(name, getattr(args, name, None)) for name in ENV_FLAGS]
    return [
        part
        for name, value in given
        if value is not None
        for part in (f"--{name.replace('_', '-')}", str(value))
    ]
