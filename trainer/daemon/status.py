"""What the daemon is doing, told three ways: the server's runs API, a terminal bar, TensorBoard.

Status is best effort: the server may be away (the daemon keeps training through that), so a
failed publish is logged and the newest status is sent again with the next update
instead of blocking the caller. Publishes are throttled to one per ``min_interval`` seconds except
for phase changes, which always go out at once.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

from tqdm import tqdm

from server.client import LeopardAPIError, ServerUnavailable

logger = logging.getLogger(__name__)

# What the daemon is doing now (the runs API's "phase").
Activity = Literal[
    "starting",
    "rolling_out",
    "creating_queries",
    "waiting_for_feedback",
    "training_reward",
    "training_agent",
    "uploading",
    "finished",
    "stopped",
]


@dataclass(frozen=True)
class RunStatus:
    """One snapshot of the run, as published.

    Attributes:
        phase: what the daemon is doing now.
        iteration: current iteration (0 = initial random rollouts).
        progress: fraction of the phase done, in [0, 1].
        message: one human line for the terminal (e.g. "3/8 answers").
        answers_needed: while waiting for feedback, the answers still wanted before the next
            iteration (None: not waiting, or waiting on a schedule rather than a count).
        metrics: the run's metrics history, one flat record per iteration or reward-model
            evaluation (the runs API replaces the whole history on every PUT).
        checkpoint: name of the latest complete checkpoint, if any.
    """

    phase: Activity = "starting"
    iteration: int = 0
    progress: float = 0.0
    message: str = ""
    answers_needed: int | None = None
    metrics: tuple[Mapping[str, Any], ...] = ()
    checkpoint: str | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.progress <= 1.0:
            raise ValueError(f"progress must lie in [0, 1], got {self.progress}")
        if self.iteration < 0:
            raise ValueError(f"iteration must be >= 0, got {self.iteration}")
        if self.answers_needed is not None and self.answers_needed < 0:
            raise ValueError(f"answers_needed must be >= 0, got {self.answers_needed}")


Publish = Callable[[RunStatus], None]


class StatusReporter:
    """Keeps the current `RunStatus` and fans it out.

    Args:
        publish: sends a status to the server; may raise when the server is away.
        tensorboard_dir: where TensorBoard event files go; None turns TensorBoard off. (A
            resumed run appends to it; an iteration that was repeated shows its points twice.)
        show_bar: draw a tqdm bar on stderr (only when stderr is a terminal).
        min_interval: minimum seconds between two publishes within a phase.
        clock: monotonic clock in seconds.
    """

    def __init__(
        self,
        publish: Publish,
        *,
        tensorboard_dir: Path | None = None,
        show_bar: bool = True,
        min_interval: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._publish = publish
        self._clock = clock
        self._min_interval = min_interval
        self._last_sent = -float("inf")
        self.status = RunStatus()
        self._show_bar = show_bar
        self._bar: tqdm[Any] | None = None
        self._writer: Any = None
        if tensorboard_dir is not None:
            # Imported here: tensorboard pulls in a lot, and tests of the rest do not need it.
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(tensorboard_dir))

    def phase(self, phase: Activity, *, iteration: int, message: str = "") -> None:
        """Enter a new phase (progress restarts at 0) and publish it at once."""
        self.status = replace(
            self.status,
            phase=phase,
            iteration=iteration,
            progress=0.0,
            message=message,
            answers_needed=None,
        )
        self._new_bar()
        self._send(force=True)

    def progress(
        self, fraction: float, *, message: str = "", answers_needed: int | None = None
    ) -> None:
        """Progress within the current phase, in [0, 1]; published at most every interval,
        except that a new ``answers_needed`` goes out at once (people watch it drop)."""
        fraction = min(max(fraction, 0.0), 1.0)
        changed = answers_needed != self.status.answers_needed
        self.status = replace(
            self.status, progress=fraction, message=message, answers_needed=answers_needed
        )
        if self._bar is not None:
            self._bar.n = round(1000 * fraction)
            self._bar.set_postfix_str(message, refresh=False)
            self._bar.refresh()
        self._send(force=changed)

    def checkpointed(self, name: str) -> None:
        """Record the latest complete checkpoint."""
        self.status = replace(self.status, checkpoint=name)
        self._send(force=True)

    def record(
        self,
        record: Mapping[str, Any],
        *,
        scalars: Mapping[str, float] | None = None,
        step: int = 0,
    ) -> None:
        """Append a flat record to the metrics history; log scalars to TensorBoard.

        Args:
            record: name -> number, string, bool or None (one entry of the runs API history).
            scalars: name -> number for TensorBoard (non-finite values are skipped).
            step: TensorBoard step of the scalars.
        """
        # The runs API refuses NaN and infinities; a diverged loss is recorded as unknown.
        clean = {k: None if _non_finite(v) else v for k, v in record.items()}
        self.status = replace(self.status, metrics=(*self.status.metrics, clean))
        if self._writer is not None and scalars:
            for name, value in scalars.items():
                if math.isfinite(value):
                    self._writer.add_scalar(name, value, global_step=step)
            self._writer.flush()
        self._send(force=True)

    def restore(self, metrics: tuple[Mapping[str, Any], ...]) -> None:
        """Take back the history a resumed run had published before it died."""
        self.status = replace(self.status, metrics=metrics)

    def close(self) -> None:
        """Close the bar and the TensorBoard writer."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def _new_bar(self) -> None:
        if self._bar is not None:
            self._bar.close()
        if not self._show_bar:
            return
        label = f"it {self.status.iteration} {self.status.phase}"
        # disable=None: a bar only on a terminal, so logs of a supervised daemon stay readable.
        self._bar = tqdm(total=1000, desc=label, disable=None, leave=False, bar_format=_BAR)

    def _send(self, *, force: bool) -> None:
        now = self._clock()
        if not force and now - self._last_sent < self._min_interval:
            return
        try:
            self._publish(self.status)
        except ServerUnavailable as error:  # the server being away must not stop training
            logger.info("status not published (%s); will resend", error)
            return
        except LeopardAPIError as error:
            logger.warning("the server refused the status: %s", error)
            return
        self._last_sent = now


def _non_finite(value: Any) -> bool:
    return isinstance(value, float) and not math.isfinite(value)


_BAR = "{desc}: {percentage:3.0f}%|{bar}| {postfix}"
