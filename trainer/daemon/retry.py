"""Capped exponential backoff with jitter around calls to a server that may be away for a while.

The daemon must outlive server restarts: every call it makes goes through `call_with_retry`,
which waits ``initial * multiplier**attempt`` seconds (capped at ``maximum``), scaled by a random
factor in ``[1 - jitter, 1]`` so that several trainers do not hammer a recovering server in
lockstep. Only transient failures are retried; a 4xx from the server is a bug or bad input and
surfaces at once.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Annotated, TypeVar

import numpy as np
from pydantic import Field, model_validator

from server.client import LeopardAPIError, ServerUnavailable
from trainer.config import Fraction, NonNegativeFloat, PositiveFloat, StrictConfig
from trainer.interrupt import StopRequested

T = TypeVar("T")

logger = logging.getLogger(__name__)

# Gateway errors come from a proxy in front of a restarting server: transient like a refused
# connection. Other 5xx are server bugs; retrying an idempotent call is still the right response.
TRANSIENT_STATUS_MIN = 500


class RetryPolicy(StrictConfig):
    """How long to keep retrying a call to an unavailable server.

    Attributes:
        initial: first delay in seconds.
        maximum: cap on a single delay in seconds.
        multiplier: growth of the delay per failed attempt.
        jitter: fraction of the delay that is randomised away (0 = none, 1 = full jitter).
        give_up_after: total seconds of retrying before the error is raised; None = forever.
    """

    initial: PositiveFloat = 0.5
    maximum: PositiveFloat = 30.0
    multiplier: Annotated[float, Field(ge=1, allow_inf_nan=False)] = 2.0
    jitter: Fraction = 0.5
    give_up_after: NonNegativeFloat | None = None

    @model_validator(mode="after")
    def _ordered(self) -> RetryPolicy:
        if self.maximum < self.initial:
            raise ValueError(f"maximum {self.maximum} is below initial {self.initial}")
        return self

    def delay(self, attempt: int, rng: np.random.Generator) -> float:
        """Seconds to wait after failed attempt number ``attempt`` (0-based)."""
        # min() before the power would overflow for large attempts; log-space keeps it finite.
        base = min(self.maximum, self.initial * self.multiplier ** min(attempt, 64))
        return base * (1.0 - self.jitter * float(rng.random()))


def is_transient(error: BaseException) -> bool:
    """Whether a failed call is worth retrying (server away or failing, not a client error)."""
    if isinstance(error, ServerUnavailable):
        return True
    return isinstance(error, LeopardAPIError) and error.status_code >= TRANSIENT_STATUS_MIN


def call_with_retry(
    call: Callable[[], T],
    *,
    policy: RetryPolicy,
    rng: np.random.Generator,
    stop: threading.Event | None = None,
    what: str = "server call",
    clock: Callable[[], float] = time.monotonic,
    quiet: bool = False,
) -> T:
    """Run ``call`` until it succeeds, sleeping with backoff between transient failures.

    Args:
        call: the request; it must be idempotent (the daemon passes idempotency keys).
        policy: delays and the overall deadline.
        rng: source of the jitter.
        stop: when set during a wait, `StopRequested` is raised instead of retrying.
        what: short description for the log lines.
        clock: monotonic clock (seconds), for the overall deadline.
        quiet: no log line per failure (the caller reports the outcome once).

    Raises:
        StopRequested: ``stop`` was set while waiting.
        ServerUnavailable | LeopardAPIError: a non-transient error, or the deadline passed.
    """
    stop = stop or threading.Event()
    started = clock()
    attempt = 0
    while True:
        try:
            return call()
        except (ServerUnavailable, LeopardAPIError) as error:
            if not is_transient(error):
                raise
            elapsed = clock() - started
            if policy.give_up_after is not None and elapsed >= policy.give_up_after:
                raise
            wait = policy.delay(attempt, rng)
            if not quiet:
                logger.warning("%s failed (%s); retrying in %.1fs", what, error, wait)
            if stop.wait(wait):
                raise StopRequested(f"stop requested while retrying {what}") from error
            attempt += 1
