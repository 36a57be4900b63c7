"""The labelling view: two fragments side by side, playing in sync; four answers, each on a key.

Both clips are one picture per frame (`webui.frames.side_by_side`), so they cannot drift apart;
a `Player` thread pushes the frames. `PairFeed` has the next pairs rendered ahead, so after an
answer the next pair swaps in at once.
"""

from __future__ import annotations

import functools
import threading
import time
from typing import Any, Protocol

import numpy as np
import viser

from server.schemas import Choice, QueryLease
from webui.frames import GAP_PIXELS
from webui.outbox import AnswerOutbox, PendingAnswer
from webui.pair_feed import PairFeed, PreparedPair
from webui.playback import SPEEDS, Player
from webui.session import Session
from webui.viser_compat import HotkeyKey, LiteralColor, show_jpeg

# (choice sent to the server, button label, hotkey, colour)
ANSWERS: tuple[tuple[Choice, str, HotkeyKey, LiteralColor], ...] = (
    ("a", "Left is better", "1", "blue"),
    ("b", "Right is better", "2", "blue"),
    ("equal", "Equal", "3", "gray"),
    ("skip", "Can't tell", "4", "gray"),
)
PLAY_KEY: HotkeyKey = "P"
NOTHING_TO_LABEL = (
    "**Nothing to label right now.** New pairs appear here by themselves as soon as the trainer "
    "sends them."
)


class LabellingView:
    """The widgets of the labelling tab for one browser, and what they do.

    Args:
        client: the browser.
        session: its signed-in session.
        feed: its pair feed.
    """

    def __init__(self, client: viser.ClientHandle, session: Session, feed: PairFeed) -> None:
        self.client = client
        self.session = session
        self.feed = feed
        self.answered = 0
        self.current: PreparedPair | None = None
        self._shown_at = 0.0
        self._lock = threading.RLock()
        self.outbox = AnswerOutbox(lambda: session.api, session.report)
        gui = client.gui
        gui.add_markdown(
            "**Which clip shows the agent doing better?** Watch both clips (they loop), then "
            "answer with a button or its key. *Can't tell* when you cannot judge."
        )
        self.gui_counter = gui.add_markdown("")
        self.gui_status = gui.add_markdown("*Fetching clips…*")
        self.gui_heading = gui.add_html("", visible=False)
        self.gui_clip = gui.add_image(
            np.full((64, 140, 3), 255, dtype=np.uint8), format="jpeg", visible=False
        )
        self.gui_frame = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0)
        self.gui_play = gui.add_button(_play_label(True), icon=viser.Icon.PLAYER_PAUSE)
        self.gui_speed = gui.add_button_group("Speed 1×", options=[f"{s:g}×" for s in SPEEDS])
        self.gui_answers = [
            gui.add_button(f"{label} [{key}]", color=colour) for _, label, key, colour in ANSWERS
        ]
        self.player = Player(show=self._show_frame)
        self._bind()
        self._set_controls_visible(False)

    def _bind(self) -> None:
        gui = self.client.gui
        for (choice, label, key, _), button in zip(ANSWERS, self.gui_answers, strict=True):
            on_answer = functools.partial(self._on_answer, choice)
            button.on_click(on_answer)
            gui.add_command(label, hotkey=key).on_trigger(on_answer)
        self.gui_play.on_click(self._on_play)
        gui.add_command("Play / pause", hotkey=PLAY_KEY).on_trigger(self._on_play)
        self.gui_speed.on_click(self._on_speed)
        self.gui_frame.on_update(self._on_scrub)

    def _on_answer(self, choice: Choice, _event: object) -> None:
        self.answer(choice)

    def _on_play(self, _event: object) -> None:
        self.toggle_play()

    def _on_speed(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        self.player.set_speed(_speed(event.target.value))
        self.gui_speed.label = f"Speed {event.target.value}"

    def _on_scrub(self, event: viser.GuiEvent[viser.GuiSliderHandle[int]]) -> None:
        if event.client is not None:  # a person dragged it (not the player moving it)
            self.player.seek(int(self.gui_frame.value))

    def start(self) -> None:
        self.player.start()
        self.refresh()

    def stop(self) -> None:
        self.player.stop()

    def toggle_play(self) -> None:
        playing = not self.player.playing
        self.player.set_playing(playing)
        self.gui_play.label = _play_label(playing)
        self.gui_play.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def refresh(self) -> None:
        """Show the next pair if none is on screen (called again while there is nothing)."""
        with self._lock:
            if self.current is None:
                self._show_next()
            self._update_counter()

    def answer(self, choice: Choice) -> None:
        """Send the answer with the seconds it took, then show the next pair at once."""
        with self._lock:
            pair = self.current
            if pair is None:
                return  # a second key press for a pair already answered
            seconds = max(time.monotonic() - self._shown_at, 1e-3)
            self.current = None
            lease = None
            try:
                # The reply carries the next lease (same env), saving a round trip; an answer
                # the server could not take now is sent again in the background.
                lease = self.outbox.send(PendingAnswer(pair.query_id, choice, seconds))
            except Exception as error:
                self.session.report(error)
            else:
                self.answered += 1
            self._show_next(lease)
            self._update_counter()

    def _show_next(self, lease: QueryLease | None = None) -> None:
        try:
            pair = self.feed.take(lease)
        except Exception as error:
            self.session.report(error)
            pair = None
        else:
            self.session.clear_error()
        if pair is None:
            self._set_controls_visible(False)
            self.gui_status.content = NOTHING_TO_LABEL if self.feed.empty else ""
            return
        with self.client.atomic():
            self.current = pair
            self.player.load(len(pair.frames), pair.fps)
            self.gui_frame.max = max(len(pair.frames) - 1, 1)
            self.gui_heading.content = _heading(pair.clip_width, pair.query_id)
            self._show_frame(0)
            self._set_controls_visible(True)
            self.gui_status.content = ""
        self._shown_at = time.monotonic()

    def _show_frame(self, frame: int) -> None:
        pair = self.current
        if pair is None or frame >= len(pair.frames):
            return
        show_jpeg(self.gui_clip, pair.frames[frame])  # JPEG already: no re-encoding
        set_value(self.gui_frame, frame)

    def _set_controls_visible(self, visible: bool) -> None:
        controls: list[_Showable] = [
            self.gui_heading,
            self.gui_clip,
            self.gui_frame,
            self.gui_play,
            self.gui_speed,
            *self.gui_answers,
        ]
        for handle in controls:
            handle.visible = visible

    def _update_counter(self) -> None:
        waiting = self.feed.ready + (self.current is not None)
        # The feed looks only so far ahead: there may be more than it has seen.
        at_least = "+" if self.feed.ahead and self.feed.ready >= self.feed.ahead else ""
        self.gui_counter.content = (
            f"Answered: **{self.answered}** · Waiting: **{waiting}{at_least}**"
        )


class _Showable(Protocol):
    visible: bool


def set_value(handle: Any, value: object) -> None:
    """Assign a GUI input's value (viser's generic handles confuse mypy's property check)."""
    handle.value = value


def _heading(clip_width: int, query_id: int) -> str:
    """Captions "Left" and "Right", each centred over its clip (shown at natural size).

    ``data-query`` names the query on screen, for tests and the latency benchmark.
    """
    cell = f"width:{clip_width}px;text-align:center"
    return (
        f'<div data-query="{query_id}" '
        'style="display:flex;font-weight:700;font-size:1.1em;padding:0 0.5em">'
        f'<div style="{cell}">◀ Left clip</div><div style="width:{GAP_PIXELS}px"></div>'
        f'<div style="{cell}">Right clip ▶</div></div>'
    )


def _play_label(playing: bool) -> str:
    return f"{'Pause' if playing else 'Play'} [{PLAY_KEY}]"


def _speed(label: str) -> float:
    return float(label.rstrip("×"))
