"""Backoff around an unavailable server: retries transient failures only, capped, stoppable."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from server.client import LeopardAPIError, ServerUnavailable
from trainer.daemon.retry import RetryPolicy, StopRequested, call_with_retry

FAST = RetryPolicy(initial=0.001, maximum=0.004, jitter=0.5)


class Flaky:
    """Fails with the given errors in turn, then returns the number of calls."""

    def __init__(self, *errors: Exception) -> None:
        self.errors = list(errors)
        self.calls = 0

    def __call__(self) -> int:
        self.calls += 1
        if self.errors:
            raise self.errors.pop(0)
        return self.calls


def test_transient_failures_are_retried_until_success() -> None:
    flaky = Flaky(ServerUnavailable("refused"), LeopardAPIError(503, "busy"), ServerUnavailable())
    result = call_with_retry(flaky, policy=FAST, rng=np.random.default_rng(0))
    assert result == 4
    assert flaky.calls == 4


def test_client_errors_surface_at_once() -> None:
    flaky = Flaky(LeopardAPIError(422, "bad shape"))
    with pytest.raises(LeopardAPIError, match="bad shape"):
        call_with_retry(flaky, policy=FAST, rng=np.random.default_rng(0))
    assert flaky.calls == 1


def test_gives_up_after_the_deadline() -> None:
    ticks = iter(range(100))
    flaky = Flaky(*[ServerUnavailable(f"down {i}") for i in range(10)])
    policy = RetryPolicy(initial=0.001, maximum=0.001, give_up_after=3)
    # The clock reads 0 at the start and then 1, 2, 3 after each failure: the third is final.
    with pytest.raises(ServerUnavailable, match="down 2"):
        call_with_retry(
            flaky, policy=policy, rng=np.random.default_rng(0), clock=lambda: next(ticks)
        )
    assert flaky.calls == 3


def test_stop_interrupts_the_wait() -> None:
    stop = threading.Event()
    stop.set()
    flaky = Flaky(ServerUnavailable("down"))
    with pytest.raises(StopRequested):
        call_with_retry(
            flaky,
            policy=RetryPolicy(initial=60, maximum=60),
            rng=np.random.default_rng(0),
            stop=stop,
        )
    assert flaky.calls == 1


def test_delays_grow_exponentially_are_capped_and_jittered_down() -> None:
    policy = RetryPolicy(initial=1.0, maximum=10.0, multiplier=2.0, jitter=0.25)
    rng = np.random.default_rng(1)
    for attempt, base in enumerate([1, 2, 4, 8, 10, 10, 10]):
        delays = [policy.delay(attempt, rng) for _ in range(200)]
        assert min(delays) >= 0.75 * base
        assert max(delays) <= base
        assert max(delays) - min(delays) > 0.1 * base  # really jittered
    assert policy.delay(10_000, rng) <= 10.0


def test_same_seed_same_delays() -> None:
    policy = RetryPolicy()
    first = [policy.delay(i, np.random.default_rng(7)) for i in range(5)]
    second = [policy.delay(i, np.random.default_rng(7)) for i in range(5)]
    assert first == second


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"initial": 0}, "initial"),
        ({"initial": 2, "maximum": 1}, "maximum"),
        ({"multiplier": 0.5}, "multiplier"),
        ({"jitter": 1.5}, "jitter"),
        ({"give_up_after": -1}, "give_up_after"),
    ],
)
def test_bad_policies_are_rejected(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        RetryPolicy(**kwargs)
