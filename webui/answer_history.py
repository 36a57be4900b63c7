"""A labeller's recent answers under the clips: both clips of each, and a choice to change.

The list is what the server holds (`GET /answers`), so it shows changes made in another tab
too. An answer a trainer has not used yet can be changed here; a used one says which run and
iteration used it. The list is rebuilt on a background thread, never on the answer's path.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable

import numpy as np
import viser

from server.client import LeopardAPIError
from server.schemas import AnswerRecord, Choice
from webui.frames import decode_jpeg
from webui.pair_feed import PairFeed
from webui.session import Session

CHOICE_LABELS: dict[Choice, str] = {
    "a": "Left is better",
    "b": "Right is better",
    "equal": "Equal",
    "skip": "Can't tell",
}
CHOICE_OF_LABEL = {label: choice for choice, label in CHOICE_LABELS.items()}
HISTORY_LENGTH = 5
POLL_SECONDS = 10.0
SETTLE_SECONDS = 0.5  # answers may change in another tab; the own ones wake the thread at once
PICTURE_WIDTH = 480
NO_ANSWERS = "*No answers yet.*"


def entry_text(record: AnswerRecord) -> str:
    """One line about an answer: its pair, its choice, and whether it can still change."""
    line = f"**Pair #{record.query_id}** (`{record.env}`): *{CHOICE_LABELS[record.choice]}*"
    if record.updated_at is not None:
        line += " (changed)"
    if record.consumed is not None:
        used = record.consumed
        return f"{line} · used by run {used.run} in iteration {used.iteration}: final"
    return f"{line} · not used by the trainer yet: you can change it"


class AnswerHistory:
    """The "Your recent answers" folder of one browser.

    Args:
        client: the browser.
        session: its signed-in session.
        feed: its pair feed (for the clips' pictures, cached on disk).
        on_changed: called after this view changed an answer (the counts may move).
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        session: Session,
        feed: PairFeed,
        *,
        on_changed: Callable[[], None] = lambda: None,
    ) -> None:
        self.client = client
        self.session = session
        self.feed = feed
        self.on_changed = on_changed
        # answer id -> (its choice, changeable, updated_at as shown; its folder)
        self._entries: dict[int, tuple[tuple[object, ...], viser.GuiFolderHandle]] = {}
        self._pictures: dict[int, np.ndarray] = {}
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        gui = client.gui
        self.gui_folder = gui.add_folder("Your recent answers", expand_by_default=True)
        with self.gui_folder:
            self.gui_message = gui.add_markdown(NO_ANSWERS, order=-1e12)  # above the entries

    def start(self) -> None:
        threading.Thread(target=self._run, name="leopard-history", daemon=True).start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def request_refresh(self) -> None:
        self._wake.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.refresh()
            self._wake.wait(POLL_SECONDS)
            self._wake.clear()
            # Let the next pair's first frames go out before the list's pictures do.
            self._stop.wait(SETTLE_SECONDS)

    def refresh(self) -> None:
        """Update the list to the server's answers: only changed entries are sent again."""
        api = self.session.api
        if api is None:
            return
        try:
            records = api.list_answers(limit=HISTORY_LENGTH)
        except Exception as error:
            self.session.report(error)
            return
        wanted = {r.id: (r.choice, r.changeable, r.updated_at) for r in records}
        with self._lock:
            stale = [i for i, (state, _) in self._entries.items() if wanted.get(i) != state]
            new = [r for r in records if r.id not in self._entries or r.id in stale]
            if not stale and not new:
                return
            pictures = {r.id: self._picture(r) for r in new}
            with self.client.atomic(), self.gui_folder:
                for answer_id in stale:
                    self._entries.pop(answer_id)[1].remove()
                for record in new:
                    folder = self._entry(record, pictures[record.id])
                    self._entries[record.id] = (wanted[record.id], folder)
                if not records:
                    self.gui_message.content = NO_ANSWERS
                elif self.gui_message.content == NO_ANSWERS:
                    self.gui_message.content = ""

    def _entry(self, record: AnswerRecord, picture: np.ndarray | None) -> viser.GuiFolderHandle:
        gui = self.client.gui
        # Newest first, wherever it was added: viser orders by ``order``.
        folder = gui.add_folder(
            f"Pair #{record.query_id}", expand_by_default=True, order=-float(record.id)
        )
        with folder:
            gui.add_markdown(entry_text(record))
            if picture is not None:
                gui.add_image(picture, format="jpeg")
            box = gui.add_dropdown(
                f"Answer to pair #{record.query_id}",
                options=list(CHOICE_LABELS.values()),
                initial_value=CHOICE_LABELS[record.choice],
                disabled=not record.changeable,
            )
            box.on_update(functools.partial(self._on_change, record))
        return folder

    def _on_change(
        self, record: AnswerRecord, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]
    ) -> None:
        if event.client is None:
            return  # set by the page itself, not by a person
        self.change(record, CHOICE_OF_LABEL[event.target.value])

    def change(self, record: AnswerRecord, choice: Choice) -> None:
        """Change a stored answer; a refusal (already used) is shown in words."""
        api = self.session.api
        if api is None or choice == record.choice:
            return
        try:
            api.change_answer(record.id, choice)
        except LeopardAPIError as error:
            self.gui_message.content = f"**Not changed:** {error.detail}"
        except Exception as error:
            self.session.report(error)
        else:
            self.gui_message.content = (
                f"Changed your answer to pair #{record.query_id} to *{CHOICE_LABELS[choice]}*."
            )
            self.on_changed()
        self._forget(record.id)  # rebuilt: the box shows what the server holds
        self.request_refresh()

    def _forget(self, answer_id: int) -> None:
        with self._lock:
            entry = self._entries.get(answer_id)
            if entry is not None:
                self._entries[answer_id] = ((), entry[1])  # no state matches: sent again

    def _picture(self, record: AnswerRecord) -> np.ndarray | None:
        """Both clips' last frames side by side (a CliffWalking frame shows the whole path)."""
        if record.id not in self._pictures:
            try:
                frames = self.feed.last_frames(record.env, (record.fragment_a, record.fragment_b))
            except Exception:
                return None  # a picture is a convenience; the line says what the answer was
            self._pictures[record.id] = scaled(decode_jpeg(frames), PICTURE_WIDTH)
        return self._pictures[record.id]


def scaled(frame: np.ndarray, width: int) -> np.ndarray:
    """``frame`` (uint8 ``[H, W, 3]``) resized to ``width`` pixels wide, keeping its aspect."""
    from PIL import Image

    height = max(round(frame.shape[0] * width / frame.shape[1]), 1)
    return np.asarray(Image.fromarray(frame).resize((width, height), Image.Resampling.BILINEAR))
