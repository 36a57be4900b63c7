"""No accidental answers, and Undo: the repeat guard and this page's stack of answers.

An answer arriving within `REPEAT_SECONDS` of the previous one (a double click, a key bounced
or pressed twice) is a repeat. Undo retracts the page's last answer on the server, which refuses
(409, with its reason) once a trainer has used it; older answers are then used too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from server.client import LeopardAPIError, LeopardClient
from server.schemas import Choice

REPEAT_SECONDS = 0.4  # a double click or a double key press lands well within this


class RepeatGuard:
    """Accepts an event unless it follows the last accepted one within ``seconds``."""

    def __init__(self, seconds: float = REPEAT_SECONDS) -> None:
        self.seconds = seconds
        self._last = -float("inf")

    def accept(self, now: float) -> bool:
        if now - self._last < self.seconds:
            return False
        self._last = now
        return True


@dataclass(frozen=True)
class GivenAnswer:
    """An answer this page gave."""

    answer_id: int
    query_id: int
    choice: Choice


@dataclass
class UndoStack:
    """This page's answers, newest last, for Undo."""

    given: list[GivenAnswer] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.given)

    def push(self, answer: GivenAnswer) -> None:
        self.given.append(answer)

    def undo(self, api: LeopardClient) -> tuple[bool, str]:
        """Retract the last answer; (whether it was, a sentence saying what happened).

        Raises:
            ServerUnavailable and other non-API errors, for the page's error line.
        """
        if not self.given:
            return False, "Nothing to undo: no answer given on this page yet."
        last = self.given[-1]
        try:
            api.retract_answer(last.answer_id)
        except LeopardAPIError as error:
            if error.status_code == 409:
                self.given.clear()  # used by a trainer: everything older is used too
            return False, f"**Cannot undo** pair #{last.query_id}: {error.detail}"
        self.given.pop()
        return True, (
            f"**Undone:** your answer to pair #{last.query_id} is taken back; the pair is open "
            "again and comes back to you later."
        )
