"""``leopard up``: the whole stack in one command.

Migrates the database, creates local tokens once (kept in the data directory, so a second
``leopard up`` carries on with the same ones), then starts the server, the trainer daemon, the web
UI and optionally the oracle as separate processes under one supervisor, the trainer at a lower
CPU priority (``--trainer-nice``). This is the one module that knows every package.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from leopard.supervisor import EXIT_BAD_INPUT, MAX_NICE, ProcessSpec, Supervisor
from trainer.daemon.cli import add_setting_flags, setting_arguments
from trainer.env_flags import ENV_HELP, add_env_flags, env_arguments

DEFAULT_ENV = "leopard/CliffWalking-v0"
# The trainer trains for minutes at a time; a person waits on the server and the UI.
DEFAULT_TRAINER_NICE = 10
TOKEN_FILE = "tokens.json"
# role on the server for each local token
LOCAL_TOKENS = {"trainer": "trainer", "labeller": "labeller", "oracle": "labeller"}


def register(subparsers: Any) -> None:
    """Add the ``up`` subcommand."""
    parser = subparsers.add_parser(
        "up",
        help="run the whole stack: server, trainer, web UI (and the oracle with --oracle)",
        description=(
            "Migrate the database, create local tokens, start the feedback server, the trainer "
            "daemon and the web UI (and the synthetic oracle with --oracle); Ctrl-C stops them."
        ),
    )
    parser.add_argument("--env", default=DEFAULT_ENV, help=f"{ENV_HELP} (default: %(default)s)")
    parser.add_argument(
        "--data-dir",
        type=Path,
        default=Path(os.environ.get("LEOPARD_DATA_DIR", "leopard-data")),
        help="database, tokens, runs and caches (default: $LEOPARD_DATA_DIR or %(default)s)",
    )
    parser.add_argument("--db", help="SQLAlchemy URL (default: SQLite in the data directory)")
    parser.add_argument("--oracle", action="store_true", help="let the synthetic oracle answer")
    parser.add_argument(
        "--oracle-demos",
        type=Path,
        help="demonstrations (from `leopard demos make`) the oracle uploads and ranks",
    )
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface for server and UI (default: %(default)s; 0.0.0.0 serves every "
        "interface, and browsers not on this machine then sign in with a token of their own)",
    )
    parser.add_argument("--port", type=int, default=8000, help="server port (default: %(default)s)")
    parser.add_argument(
        "--ui-port", type=int, default=8080, help="web UI port (default: %(default)s)"
    )
    parser.add_argument("--run", help="trainer run name (default: the trainer's)")
    parser.add_argument(
        "--config", type=Path, help="trainer config file (TOML or YAML), passed on to the trainer"
    )
    parser.add_argument(
        "--trainer-nice",
        type=niceness,
        default=DEFAULT_TRAINER_NICE,
        metavar="N",
        help="run the trainer at this niceness, 0 (as the others) to 19, so that its training "
        "gives way to the server and the web UI on a shared machine (default: %(default)s)",
    )
    parser.add_argument(
        "--exit-when-trained",
        action="store_true",
        help="stop everything once the trainer has finished its iterations",
    )
    add_setting_flags(parser)  # passed on to `leopard trainer`
    add_env_flags(parser)  # checked here first, then passed on to `leopard trainer`
    parser.set_defaults(handler=run)


def niceness(text: str) -> int:
    """``--trainer-nice``'s value: an integer from 0 to `MAX_NICE`."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_NICE:
        raise argparse.ArgumentTypeError(
            f"must be an integer from 0 (no lower priority) to {MAX_NICE} (the lowest), "
            f"got {text!r}"
        )
    return value


def database_url(args: argparse.Namespace) -> str:
    if args.db:
        return str(args.db)
    return f"sqlite:///{(args.data_dir / 'leopard.db').resolve()}"


def ensure_tokens(data_dir: Path, db_url: str) -> dict[str, str]:
    """Create the local tokens on first use and keep them (0600) for later runs."""
    from server.db import Database
    from server.tokens import create_token

    path = data_dir / TOKEN_FILE
    tokens: dict[str, str] = json.loads(path.read_text()) if path.exists() else {}
    missing = [name for name in LOCAL_TOKENS if name not in tokens]
    if not missing:
        return tokens
    database = Database(db_url)
    try:
        with database.writer() as session:
            for name in missing:
                tokens[name] = create_token(
                    session=session, name=f"local-{name}", role=LOCAL_TOKENS[name]
                )
            session.commit()
    finally:
        database.dispose()
    path.touch(mode=0o600)
    path.write_text(json.dumps(tokens, indent=2))
    return tokens


def leopard_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "leopard.cli", *args]


def trainer_args(args: argparse.Namespace) -> list[str]:
    config = ["--config", str(args.config)] if args.config else []
    run = ["--run", args.run] if args.run else []
    return run + config + setting_arguments(args) + env_arguments(args)


def oracle_args(args: argparse.Namespace) -> list[str]:
    extra = ["--demos", str(args.oracle_demos)] if args.oracle_demos else []
    return extra + (["--seed", str(args.seed)] if args.seed is not None else [])


def process_specs(
    args: argparse.Namespace, db_url: str, tokens: dict[str, str], env_name: str | None = None
) -> list[ProcessSpec]:
    """The processes to start; ``env_name`` is the env's name on the server (default: --env)."""
    env_name = env_name or args.env
    server_url = f"http://{args.host}:{args.port}"
    data_dir = str(args.data_dir)
    specs = [
        ProcessSpec(
            "server",
            leopard_command(
                "server", "--db", db_url, "--host", args.host, "--port", str(args.port)
            ),
            restart=True,  # the trainer and the UI ride out its restart (they retry)
            ready=lambda: server_healthy(server_url),
        ),
        ProcessSpec(
            "trainer",
            leopard_command(
                "trainer",
                "--server",
                server_url,
                "--env",
                args.env,
                "--data-dir",
                data_dir,
                "--no-progress",
                *trainer_args(args),
            ),
            restart=True,
            env={"LEOPARD_TOKEN": tokens["trainer"]},
            nice=args.trainer_nice,
            ready=lambda: env_registered(server_url, tokens["trainer"], env_name),
        ),
        ProcessSpec(
            "ui",
            leopard_command(
                "ui",
                "--server",
                server_url,
                "--host",
                args.host,
                "--port",
                str(args.ui_port),
                "--cache-dir",
                str(args.data_dir / "render-cache"),
            ),
            restart=True,
            env={"LEOPARD_TOKEN": tokens["labeller"]},
        ),
    ]
    if args.oracle:
        specs.append(
            ProcessSpec(
                "oracle",
                leopard_command(
                    "oracle",
                    "--server",
                    server_url,
                    "--env",
                    env_name,
                    "--token",
                    tokens["oracle"],
                    *oracle_args(args),
                ),
                restart=True,
            )
        )
    return specs


def env_registered(url: str, token: str, env: str) -> bool:
    """The trainer registers the env; the oracle and the UI need it, so they start after."""
    from server.client import LeopardAPIError, LeopardClient, ServerUnavailable

    try:
        with LeopardClient(url, token, timeout=2.0) as client:
            client.get_env(env)
        return True
    except (LeopardAPIError, ServerUnavailable):
        return False


def server_healthy(url: str) -> bool:
    import httpx  # only when running: keeps `leopard --help` instant

    try:
        return httpx.get(f"{url}/api/v1/health", timeout=2.0).status_code == 200
    except httpx.HTTPError:
        return False


def port_problem(host: str, ports: Mapping[str, int]) -> str | None:
    """Why the server or the UI could not listen on its port (``ports``: flag -> port), or
    None. Without this check a port held by another program (an earlier `up` still running)
    shows up later as a misleading error of whichever child first reaches that program."""
    if len(set(ports.values())) < len(ports):
        return f"{' and '.join(ports)} must differ, got {sorted(ports.values())}"
    for flag, port in ports.items():
        if not 0 < port < 65536:
            return f"{flag} must lie in 1..65535, got {port}"
        try:
            family, kind, proto, _name, address = socket.getaddrinfo(
                host, port, type=socket.SOCK_STREAM
            )[0]
            with socket.socket(family, kind, proto) as probe:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn does
                probe.bind(address)
        except OSError as error:
            return (
                f"cannot listen on {host}:{port} ({flag}): {error.strerror or error}; is another "
                f"`leopard up` or server running there? Stop it or pass another {flag}"
            )
    return None


def checked_env_name(args: argparse.Namespace) -> str:
    """Make the trainer's start-up checks that need no server (env, flags, budget) here, so a
    mistake stops everything before it starts; returns the env's name on the server.

    Raises:
        StartupError | ConfigError: one line naming the problem.
    """
    from trainer.daemon.cli import SETTING_FLAGS
    from trainer.daemon.startup import DaemonOptions, check_settings

    options = DaemonOptions(
        server="",
        token=None,
        env=args.env,
        config_path=args.config,
        flags={name: getattr(args, name) for name in SETTING_FLAGS},
        env_package=args.env_package,
        env_kwargs=args.env_kwargs,
        horizon=args.horizon,
    )
    settings, _config, _given = check_settings(options)
    return settings.name


def directory_problem(directory: Path) -> str | None:
    """Why ``directory`` cannot hold the stack's data (created if missing); None: it can."""
    if directory.exists() and not directory.is_dir():
        return "it is a file, not a directory"
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=directory):
            return None
    except OSError as error:
        return f"cannot be created or written in ({error.strerror})"


def run(args: argparse.Namespace) -> int:
    from server.dbcheck import DatabaseUnusable, check_database
    from server.migrate import upgrade
    from trainer.config import ConfigError
    from trainer.daemon.preflight import StartupError

    try:
        env_name = checked_env_name(args)
    except (StartupError, ConfigError) as error:
        print(f"leopard up: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    problem = port_problem(args.host, {"--port": args.port, "--ui-port": args.ui_port})
    if problem is not None:
        print(f"leopard up: error: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    problem = directory_problem(args.data_dir)
    if problem is not None:
        print(f"leopard up: error: --data-dir {args.data_dir}: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    db_url = database_url(args)
    try:
        check_database(db_url)
    except DatabaseUnusable as error:
        print(f"leopard up: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    upgrade(db_url)
    tokens = ensure_tokens(args.data_dir, db_url)
    specs = process_specs(args, db_url, tokens, env_name)
    pid_dir = args.data_dir / "pids"
    pid_dir.mkdir(exist_ok=True)

    def record_pid(name: str, pid: int) -> None:
        (pid_dir / f"{name}.pid").write_text(str(pid))

    supervisor = Supervisor(specs, on_start=record_pid)
    print(
        f"leopard up: open http://{args.host}:{args.ui_port} to label "
        f"(labeller token: {tokens['labeller']}); API at http://{args.host}:{args.port}/docs; "
        f"Ctrl-C stops everything",
        flush=True,
    )
    code = supervisor.run(until_exit_of="trainer" if args.exit_when_trained else None)
    # Every child is gone; skip the interpreter's teardown (SQLAlchemy, Alembic: up to a second
    # on a busy machine) so that Ctrl-C is over quickly.
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
