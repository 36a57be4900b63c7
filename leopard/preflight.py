"""Checks the compose stack runs once before (and between) its long-lived services.

Docker restarts a failed container whatever its exit code, so a mistake of the operator (an
empty or wrong token) must be found by a one-shot service that fails once, with one line,
before the services with a restart policy start::

    python -m leopard.preflight tokens --server URL trainer:LEOPARD_TRAINER_TOKEN ...
    python -m leopard.preflight env-registered --server URL --env ENV   # token: $LEOPARD_TOKEN

``tokens`` checks that each named variable holds a token the server accepts with that role
(exit 2 otherwise); ``env-registered`` is the trainer's healthcheck: it has registered its env,
so the oracle and the UI can start.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from server.client import LeopardAPIError, LeopardClient, ServerUnavailable

EXIT_BAD_INPUT = 2
ROLES_ACCEPTED = {"trainer": ("trainer", "admin"), "labeller": ("labeller", "admin")}


def check_tokens(server: str, needs: Sequence[str]) -> str | None:
    """The first problem with the ``role:VARIABLE`` tokens, or None when all are fine."""
    for need in needs:
        role, _, variable = need.partition(":")
        if role not in ROLES_ACCEPTED or not variable:
            return f"{need!r}: write ROLE:VARIABLE with ROLE one of {sorted(ROLES_ACCEPTED)}"
        token = os.environ.get(variable, "").strip()
        if not token:
            return (
                f"{variable} is empty: create a {role} token "
                f"(docker-compose run --rm server token create --role {role} --name NAME) "
                "and put it in .env"
            )
        try:
            with LeopardClient(server, token, timeout=5.0) as client:
                me = client.whoami()
        except LeopardAPIError as error:
            return f"the server refused {variable} ({error.detail}); create a new {role} token"
        if me.role not in ROLES_ACCEPTED[role]:
            return f"{variable} belongs to '{me.name}' with role {me.role}, not {role}"
    return None


def env_registered(server: str, env: str, token: str) -> bool:
    try:
        with LeopardClient(server, token, timeout=5.0) as client:
            client.get_env(env)
    except (LeopardAPIError, ServerUnavailable):
        return False
    return True


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m leopard.preflight")
    commands = parser.add_subparsers(dest="command", required=True)
    tokens = commands.add_parser("tokens", help="check tokens in environment variables")
    tokens.add_argument("--server", required=True)
    tokens.add_argument("needs", nargs="+", metavar="ROLE:VARIABLE")
    env = commands.add_parser("env-registered", help="exit 0 once the env is on the server")
    env.add_argument("--server", required=True)
    env.add_argument("--env", required=True)
    args = parser.parse_args(argv)
    if args.command == "tokens":
        try:
            problem = check_tokens(args.server, args.needs)
        except ServerUnavailable as error:
            problem = f"the server at {args.server} is not answering ({error})"
        if problem is not None:
            print(f"leopard preflight: {problem}", file=sys.stderr)
            return EXIT_BAD_INPUT
        return 0
    return 0 if env_registered(args.server, args.env, os.environ.get("LEOPARD_TOKEN", "")) else 1


if __name__ == "__main__":
    raise SystemExit(main())
