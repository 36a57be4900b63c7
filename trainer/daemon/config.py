"""The trainer's configuration: the env's defaults, then a TOML or YAML file, then flags.

File layout (every table and key optional; unknown ones are errors that name them). The keys
are `trainer.config.LoopConfig`'s fields, plus ``[wait]`` and ``[retry]``; each flag of
``leopard trainer`` has the same name (``--rollout-steps`` sets ``rollout_steps``)::

    seed = 0
    iterations = 8                # n_iters of Algorithm 1
    rollout_steps = 256000        # n_rollout_steps, split over iterations + 1
    queries_per_iteration = 32    # preference queries created per iteration
    fragment_length = 16
    newest_fraction = 0.5         # probability a fragment comes from the newest rollouts
    device = "cpu"                # the reward model's and the agent's torch device
    horizon = 200                 # envs beyond the paper's: fixed episode length (--horizon)
    early_end = "tail_reward"     # envs beyond the paper's: how the agent meets an early end

    [wait]                        # when to stop waiting for people
    mode = "answers"              # "answers": at least min_answers new answers; "schedule"
    min_answers = 16
    interval_seconds = 600.0      # "schedule": proceed this long after the queries went out
    poll_seconds = 2.0            # sleep between two polls of the feedback feed
    server_seconds = 10.0         # start-up gives up on a server it never reached after this

    [retry]                       # backoff while the server is away (trainer.daemon.retry)
    initial = 0.5
    maximum = 30.0

    [reward_model]                # trainer.config.RewardNetConfig (hidden_sizes, inputs, ...)
    [reward_training]             # trainer.config.RewardTrainingConfig (learning_rate, ...)
    [agent]                       # SB3 hyperparameter overrides on top of RL Zoo's

Defaults for the budget come from the paper's per-env table (`trainer.envs.defaults`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field

from trainer.config import (
    LoopConfig,
    NonNegativeFloat,
    PositiveFloat,
    StrictConfig,
    merge_tables,
    parse_config,
    read_config_file,
)
from trainer.daemon.retry import RetryPolicy


class WaitPolicy(StrictConfig):
    """When an iteration stops waiting for people and trains on what it has.

    Attributes:
        mode: ``"answers"`` waits for at least ``min_answers`` answers since the last pull;
            ``"schedule"`` waits ``interval_seconds`` after the iteration's queries went out.
        min_answers: K of the ``"answers"`` mode.
        interval_seconds: the period of the ``"schedule"`` mode.
        poll_seconds: sleep between polls of the feedback feed (the daemon never spins).
        server_seconds: how long start-up keeps trying a server it has never reached before
            it gives up (exit 2); once reached, a server that goes away is waited for forever.
    """

    mode: Literal["answers", "schedule"] = "answers"
    min_answers: int = Field(default=16, ge=0)
    interval_seconds: NonNegativeFloat = 600.0
    poll_seconds: PositiveFloat = 2.0
    server_seconds: NonNegativeFloat = 10.0


class TrainerConfig(LoopConfig):
    """Everything that shapes one run of the trainer daemon: the loop's settings, plus when to
    stop waiting for people and how to ride out a server that is away."""

    wait: WaitPolicy = WaitPolicy()
    retry: RetryPolicy = RetryPolicy()
    # The fixed episode length of an env beyond the paper's (``--horizon``); read before the env
    # is made, since the env's settings depend on it. None: the env's max_episode_steps.
    horizon: Annotated[int, Field(ge=1)] | None = None


# Flags named ``wait_<key>`` set ``<key>`` of the [wait] table.
WAIT_PREFIX = "wait_"


def load_trainer_config(
    path: Path | None,
    *,
    defaults: Mapping[str, Any] | None = None,
    flags: Mapping[str, Any] | None = None,
) -> TrainerConfig:
    """Build the configuration: defaults, then the file, then command-line flags.

    Args:
        path: the config file, or None.
        defaults: per-env defaults, lowest precedence; a table here (``reward_training``) is
            merged key by key with the file's table of that name.
        flags: values given on the command line (None values are ignored); ``wait_<key>``
            sets ``<key>`` of ``[wait]``.

    Raises:
        ConfigError: one line naming the file or the flag, the key and the problem.
    """
    values = dict(defaults or {})
    layers: list[tuple[str, Mapping[str, Any]]] = []
    if path is not None:
        layers.append((f"config file {path}", read_config_file(path)))
    given = {key: value for key, value in (flags or {}).items() if value is not None}
    wait = {
        key.removeprefix(WAIT_PREFIX): given.pop(key)
        for key in list(given)
        if key.startswith(WAIT_PREFIX)
    }
    layers.append(("command line", given | ({"wait": wait} if wait else {})))
    config = parse_config(TrainerConfig, values, where="defaults")
    # Each layer is checked on top of those below it, so an error names where it came from.
    for where, layer in layers:
        values = merge_tables(values, layer)
        config = parse_config(TrainerConfig, values, where=where)
    return config
