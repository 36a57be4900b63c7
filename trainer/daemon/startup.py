"""Starting ``leopard trainer``: every check that can fail, before torch is even imported.

Configuration, env, token and the server's env registration are checked first, so a mistake
is reported in about a second with one line and exit code 2; only then is the heavy part
(`trainer.daemon.daemon`: torch, SB3, the loop) loaded.
"""

from __future__ import annotations

import logging
import re
import signal
import sys
import threading
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import IO, Any
from urllib.parse import urlsplit

import numpy as np

from server.client import LeopardAPIError, LeopardClient, ServerUnavailable
from server.schemas import NAME_PATTERN
from trainer.config import ConfigError, read_config_file
from trainer.daemon.config import TrainerConfig, load_trainer_config
from trainer.daemon.preflight import StartupError, check_token, ensure_env
from trainer.daemon.retry import call_with_retry
from trainer.daemon.runlock import lock_run_directory
from trainer.daemon.server_source import ServerFeedback
from trainer.env_settings import EnvSettings, describe, env_settings
from trainer.envs import array_spec
from trainer.envs.defaults import ENV_DEFAULTS
from trainer.envs.ref import EnvRef
from trainer.envs.resolve import EnvError, parse_kwargs, resolve_env
from trainer.interrupt import StopRequested
from trainer.replay_memory import (
    SB3_BUFFER_SIZE,
    available_memory_bytes,
    gigabytes,
    transition_bytes,
)

EXIT_BAD_START = 2
MAX_RUN_NAME = 200  # as the server's RunName

logger = logging.getLogger("leopard.trainer")


@dataclass(frozen=True)
class DaemonOptions:
    """The command line of ``leopard trainer``."""

    server: str
    token: str | None
    env: str
    run: str | None = None
    config_path: Path | None = None
    data_dir: Path = Path("leopard-data")
    register: bool = True
    progress: bool = True
    flags: Mapping[str, Any] = field(default_factory=dict)
    env_package: str | None = None
    env_kwargs: str | None = None
    horizon: int | None = None
    task: str | None = None


@dataclass(frozen=True)
class Prepared:
    """Checked settings and a working connection, ready to build the daemon from.

    Attributes:
        config: the run's configuration.
        env: the env the run trains in.
        env_name: its name on the server.
        run: the run's name.
        run_dir: ``<data dir>/runs/<run>``, created.
        client: authenticated with a trainer or admin token.
        server: the run's retrying server connection.
        progress: whether to draw a terminal bar.
        run_lock: the run directory's lock, held while this process lives.
    """

    config: TrainerConfig
    env: EnvRef
    env_name: str
    run: str
    run_dir: Path
    client: LeopardClient
    server: ServerFeedback
    progress: bool
    run_lock: IO[str] | None = None


def install_signal_handlers(stop: threading.Event) -> None:
    """First SIGTERM/SIGINT sets ``stop``; a second raises KeyboardInterrupt at once."""

    def handle(signum: int, _frame: FrameType | None) -> None:
        if stop.is_set():
            raise KeyboardInterrupt  # second request: leave now, the checkpoint stays valid
        logger.warning("%s: stopping at the next safe point", signal.Signals(signum).name)
        # Set from another thread: the main thread may hold the Event's lock right now.
        threading.Thread(target=stop.set, daemon=True).start()

    signal.signal(signal.SIGTERM, handle)
    signal.signal(signal.SIGINT, handle)


def prepare(options: DaemonOptions, stop: threading.Event) -> Prepared:
    """Check everything that can be checked before training starts.

    Raises:
        StartupError | ConfigError: one line saying what to fix.
        StopRequested: stopped while waiting for the server to come up.
    """
    settings, config, given = check_settings(options)
    env, env_name = settings.env, settings.name
    for line in describe(settings, config, given=given):
        print(f"leopard trainer: {line}", flush=True)
    if not options.token:
        raise StartupError("no token: pass --token or set LEOPARD_TOKEN")
    check_server_url(options.server)
    run = options.run or f"{env.key}-s{config.seed}"
    check_run_name(run)
    run_dir = options.data_dir / "runs" / run
    run_lock = lock_run_directory(run_dir, run)  # before the server hears of this trainer
    client = LeopardClient(options.server, options.token)
    # Jitter has its own Generator: retries must not shift what the loop samples.
    jitter = np.random.default_rng([config.seed, 1])

    def retry(what: str, request: Any) -> Any:
        return call_with_retry(request, policy=config.retry, rng=jitter, stop=stop, what=what)

    first_contact(client, config, jitter, stop)
    check_token(client, retry)
    public = ensure_env(
        client,
        retry,
        env=env_name,
        spec=array_spec(env),
        fragment_length=config.fragment_length,
        register=options.register,
        registration=registration(env, task=options.task),
    )
    if options.task is not None and public.task != options.task:
        retry("task update", lambda: client.update_env(env_name, task=options.task or ""))
    server = ServerFeedback(
        client, env=env_name, run=run, retry=config.retry, rng=jitter, stop=stop
    )
    return Prepared(config, env, env_name, run, run_dir, client, server, options.progress, run_lock)


def check_settings(options: DaemonOptions) -> tuple[EnvSettings, TrainerConfig, dict[str, str]]:
    """The checks that need no server (env, config file, flags, budget); `leopard up` makes
    them too, before it starts anything.

    Returns:
        The env's settings, the configuration, and where each given key came from.

    Raises:
        StartupError | ConfigError: one line saying what to fix.
    """
    file = read_config_file(options.config_path) if options.config_path else {}
    settings = resolve_settings(options, file.get("horizon"))
    flags = {**options.flags, "horizon": options.horizon}
    config = load_trainer_config(options.config_path, defaults=settings.defaults, flags=flags)
    given = {key: "config file" for key in file} | {
        key: "command line" for key, value in flags.items() if value is not None
    }
    check_budget(settings, config)
    check_replay_memory(settings, config, available=available_memory_bytes())
    return settings, config, given


def check_run_name(run: str) -> None:
    """The server's rule for run names, checked before the run directory is made from it
    (``--run ../x`` would otherwise make a directory outside the data directory)."""
    if len(run) > MAX_RUN_NAME or not re.fullmatch(NAME_PATTERN, run):
        raise StartupError(
            f"--run {run!r} is not a run name: letters, digits and _ . : @ - only, not only "
            f"dots, at most {MAX_RUN_NAME} characters"
        )


def check_server_url(url: str) -> None:
    """``--server`` must be an http(s) base URL with a host."""
    parsed = urlsplit(url)
    if parsed.scheme not in ("http", "https") or not parsed.hostname:
        raise StartupError(
            f"--server {url!r} is not an http(s) URL with a host, e.g. http://127.0.0.1:8000"
        )


def first_contact(
    client: LeopardClient, config: TrainerConfig, jitter: np.random.Generator, stop: threading.Event
) -> None:
    """Reach the server within ``[wait] server_seconds``: a server never reached is most often a
    wrong ``--server`` or one not started, which waiting forever would hide."""
    deadline = config.wait.server_seconds
    policy = config.retry.model_copy(update={"give_up_after": deadline})
    try:
        call_with_retry(
            client.health, policy=policy, rng=jitter, stop=stop, what="first contact", quiet=True
        )
    except ServerUnavailable as error:
        raise StartupError(
            f"no server answers at {client.base_url} (tried for {deadline:g} s: {error}); "
            "start it or fix --server (--wait-server-seconds waits longer)"
        ) from error
    except LeopardAPIError as error:
        raise StartupError(
            f"the server at {client.base_url} answered its health check with {error}; "
            "is --server a leopard server?"
        ) from error


def resolve_settings(options: DaemonOptions, file_horizon: Any) -> EnvSettings:
    """The env the options name, checked, and its settings (`trainer.env_settings`)."""
    horizon = options.horizon if options.horizon is not None else file_horizon
    if horizon is not None and (not isinstance(horizon, int) or horizon < 1):
        raise StartupError(f"horizon must be a whole number >= 1, got {horizon!r}")
    try:
        kwargs = parse_kwargs(options.env_kwargs)
        env = resolve_env(options.env, package=options.env_package, kwargs=kwargs, horizon=horizon)
        return env_settings(env)
    except EnvError as error:
        raise StartupError(str(error)) from None


def registration(env: EnvRef, *, task: str | None) -> dict[str, Any]:
    """What the server stores so that the UI and the oracle make the same env."""
    table = ENV_DEFAULTS.get(env.id)
    default_task = table.task if table is not None else ""
    return {
        "gym_id": env.id,
        "entry_point": env.entry_point,
        "env_package": env.package,
        "kwargs": dict(env.kwargs),
        "task": task if task is not None else default_task,
        "render_path": env.render_path or "render_state",
    }


def check_budget(settings: EnvSettings, config: TrainerConfig) -> None:
    """Fragments must fit an episode, and the random rollouts must complete at least one
    episode per environment, or there is nothing to draw fragments from."""
    horizon = settings.horizon
    if config.fragment_length > horizon:
        raise StartupError(
            f"fragment_length {config.fragment_length} exceeds the horizon {horizon}"
        )
    n_envs = config.n_envs or settings.zoo.n_envs
    steps = config.steps_per_iteration
    if steps < n_envs * horizon:
        raise StartupError(
            f"rollout_steps {config.rollout_steps} gives {steps} steps per phase "
            f"(over iterations + 1 = {config.iterations + 1} phases), fewer than one "
            f"episode of {horizon} steps in each of the {n_envs} environments"
        )


def check_replay_memory(
    settings: EnvSettings, config: TrainerConfig, *, available: int | None
) -> None:
    """SAC's replay buffer (`trainer.replay_memory`) must fit in half the memory available
    (None: unknown, not checked): the rollouts, the reward model and, under `leopard up`, the
    server and the UI need the rest."""
    if settings.algorithm != "SAC" or available is None:
        return
    agent = {**settings.zoo.hyperparameters, **config.agent}
    per_transition = transition_bytes(
        settings.observation_space,
        settings.action_space,
        optimize_memory_usage=bool(agent.get("optimize_memory_usage", False)),
    )
    size = int(agent.get("buffer_size", SB3_BUFFER_SIZE))
    needed = size * per_transition
    if needed <= available / 2:
        return
    fits = _two_digits(available / 4 / per_transition)
    raise StartupError(
        f"SAC's replay buffer of buffer_size {size} transitions ({per_transition / 1e3:.1f} kB "
        f"each) would take {gigabytes(needed)}, more than half of the {gigabytes(available)} "
        "of memory available, and every checkpoint writes all of it to disk: set a smaller "
        f"buffer_size under [agent] in --config, e.g. buffer_size = {fits} "
        f"({gigabytes(fits * per_transition)})"
    )


def _two_digits(value: float) -> int:
    """``value`` rounded down to two significant digits (at least 1)."""
    if value < 100:
        return max(int(value), 1)
    scale = 10 ** (len(str(int(value))) - 2)
    return int(value) // scale * scale


def main(options: DaemonOptions) -> int:
    """``leopard trainer``: check, then run until done or stopped; returns the exit code."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s: %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # one line per request drowns the log
    # PyOpenGL (under MuJoCo's EGL) says at INFO that its optional accelerator is missing.
    logging.getLogger("OpenGL").setLevel(logging.WARNING)
    stop = threading.Event()
    install_signal_handlers(stop)
    try:
        ready = prepare(options, stop)
    except (StartupError, ConfigError) as error:
        print(f"leopard trainer: error: {error}", file=sys.stderr)
        return EXIT_BAD_START
    except StopRequested:
        return 0
    except KeyboardInterrupt:
        return 130
    from trainer.daemon.daemon import run_daemon  # torch and SB3: only once the checks passed

    return run_daemon(ready, stop)
