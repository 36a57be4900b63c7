"""A clock that calls a function at a fixed rate on its own thread (real-time play).

It keeps its schedule by the monotonic clock; a tick that runs late delays the next one rather
than causing a burst of catch-up ticks, so a person never sees the env jump several steps.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class PlayClock:
    """Calls ``tick`` ``rate`` times a second until it returns False or `stop` is called.

    Args:
        tick: one step of play; returns False when there is nothing more to play.
        rate: ticks per second (> 0).
        name: the thread's name.
    """

    def __init__(self, tick: Callable[[], bool], *, rate: float, name: str) -> None:
        self.tick = tick
        self._period = self._period_of(rate)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    @staticmethod
    def _period_of(rate: float) -> float:
        if not rate > 0:
            raise ValueError(f"the play rate must be above 0 steps per second, got {rate}")
        return 1.0 / rate

    def set_rate(self, rate: float) -> None:
        """Change the rate from the next tick on."""
        self._period = self._period_of(rate)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        """Stop ticking (a tick already running finishes); safe to call from ``tick`` itself."""
        self._stop.set()

    def join(self, timeout: float) -> None:
        """Wait until the thread has ended (not from ``tick``: it would wait for itself)."""
        self._thread.join(timeout)

    @property
    def running(self) -> bool:
        return self._thread.is_alive() and not self._stop.is_set()

    def _run(self) -> None:
        due = time.monotonic() + self._period
        while not self._stop.wait(max(0.0, due - time.monotonic())):
            if not self.tick():
                return
            due = max(due + self._period, time.monotonic())
