"""Answers the server could not take yet, sent again until it does.

A labeller's answer must survive the server being away for a moment (restarted by
``leopard up``, a network blip): the page moves on at once and `AnswerOutbox` keeps sending the
answer in the background. The lease lives in the database, so it is still held when the server
is back. Sending twice stores once: if a first attempt was stored but its reply was lost, the
server refuses the repeat with "you already answered", which here means done.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

from server.client import LeopardAPIError, LeopardClient, ServerUnavailable
from server.schemas import AnswerPublic, Choice

RETRY_SECONDS = 1.0
ALREADY_ANSWERED = "you already answered"
TRANSIENT_STATUS_MIN = 500


@dataclass(frozen=True)
class PendingAnswer:
    query_id: int
    choice: Choice
    seconds: float


def is_transient(error: Exception) -> bool:
    """The server is away or failing: sending again later may succeed."""
    if isinstance(error, ServerUnavailable):
        return True
    return isinstance(error, LeopardAPIError) and error.status_code >= TRANSIENT_STATUS_MIN


class AnswerOutbox:
    """Sends answers, keeping those that failed for a transient reason until they are stored.

    Args:
        api: the signed-in client (called from the background thread too).
        report: told about an answer the server refused for good (e.g. its lease expired).
        retry_seconds: the pause between two rounds of sending again.
    """

    def __init__(
        self,
        api: Callable[[], LeopardClient | None],
        report: Callable[[Exception], None],
        *,
        retry_seconds: float = RETRY_SECONDS,
    ) -> None:
        self.api = api
        self.report = report
        self.retry_seconds = retry_seconds
        self._pending: list[PendingAnswer] = []
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._closed = threading.Event()

    @property
    def pending(self) -> int:
        with self._lock:
            return len(self._pending)

    def send(
        self, answer: PendingAnswer, *, lease_next: bool = True, next_run: str | None = None
    ) -> AnswerPublic:
        """Send ``answer`` now (asking for the next lease, of ``next_run`` if given); keep it if
        the server is away.

        Returns:
            The stored answer; its ``next`` is the next lease, or None when none is left.

        Raises:
            LeopardAPIError: the server refused the answer (a 4xx).
        """
        api = self.api()
        if api is None:
            raise ServerUnavailable("not signed in")
        try:
            reply = api.answer_query(
                answer.query_id,
                answer.choice,
                answer.seconds,
                lease_next=lease_next,
                next_run=next_run,
            )
        except (ServerUnavailable, LeopardAPIError) as error:
            if not is_transient(error):
                raise
            self._keep(answer)
            raise
        return reply

    def close(self) -> None:
        self._closed.set()

    def _keep(self, answer: PendingAnswer) -> None:
        with self._lock:
            self._pending.append(answer)
            if self._worker is None:
                self._worker = threading.Thread(target=self._resend, daemon=True)
                self._worker.start()

    def _resend(self) -> None:
        while not self._closed.wait(self.retry_seconds):
            with self._lock:
                if not self._pending:  # decided under the lock, so `_keep` starts a new one
                    self._worker = None
                    return
                batch = list(self._pending)
            for answer in batch:
                if self._try_once(answer):
                    with self._lock:
                        self._pending.remove(answer)

    def _try_once(self, answer: PendingAnswer) -> bool:
        """Whether ``answer`` is settled (stored, or refused for good)."""
        api = self.api()
        if api is None:
            return False
        try:
            api.answer_query(answer.query_id, answer.choice, answer.seconds)
        except (ServerUnavailable, LeopardAPIError) as error:
            if is_transient(error):
                return False
            if isinstance(error, LeopardAPIError) and ALREADY_ANSWERED in error.detail:
                return True  # an earlier attempt was stored; its reply was lost
            self.report(error)
            return True
        return True
