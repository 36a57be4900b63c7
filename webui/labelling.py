"""The labelling view: two fragments side by side, playing in sync; four answers, each on a key.

Both clips are one picture per frame (`webui.frames.side_by_side`), so they cannot drift apart;
a `Player` thread pushes the frames. `PairFeed` has the next pairs rendered ahead, so after an
answer the next pair swaps in at once.

No accidental answers (`webui.undo`): an answer arriving within `REPEAT_SECONDS` of the
previous one (a double click, a key bounced or held) is ignored, and the line under the counts
says what was answered. `Undo` takes the last answer back while no trainer has used it (the
server refuses later, and the page shows its reason). The task description, the counts and the
trainer's state come from the server (`webui.progress`), so they survive a reload.
"""

from __future__ import annotations

import functools
import threading
import time
from typing import Any, Protocol

import numpy as np
import viser

from server.client import LeopardAPIError
from server.schemas import Choice, QueryLease
from webui.answer_history import CHOICE_LABELS, AnswerHistory
from webui.frames import GAP_PIXELS
from webui.outbox import AnswerOutbox, PendingAnswer
from webui.pair_feed import PairFeed, PreparedPair
from webui.playback import SPEEDS, Player
from webui.progress import (
    Progress,
    counter_text,
    fetch_progress,
    nothing_to_label_text,
    trainer_text,
)
from webui.session import Session
from webui.task_chooser import TaskChooser
from webui.undo import GivenAnswer, RepeatGuard, UndoStack
from webui.viser_compat import HotkeyKey, LiteralColor, show_jpeg

# (choice sent to the server, button label, hotkey, colour)
ANSWERS: tuple[tuple[Choice, str, HotkeyKey, LiteralColor], ...] = (
    ("a", CHOICE_LABELS["a"], "1", "blue"),
    ("b", CHOICE_LABELS["b"], "2", "blue"),
    ("equal", CHOICE_LABELS["equal"], "3", "gray"),
    ("skip", CHOICE_LABELS["skip"], "4", "gray"),
)
PLAY_KEY: HotkeyKey = "P"
UNDO_KEY: HotkeyKey = "U"
PROGRESS_SECONDS = 2.0
SIDES = ("Left", "Right")
# The clip image is the component right after the heading; scaled up, it fills the panel. In the
# page's style sheet once (`webui.app`), not in each heading: a new <style> with every pair
# made the browser restyle the whole page on the answer's path.
CLIP_FILLS_WIDTH = "div:has(> [data-query]) + div img {width:100% !important}"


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
        self.waiting = 0
        self.progress: Progress | None = None
        self.current: PreparedPair | None = None
        self.given = UndoStack()  # this page's answers, for Undo
        self.guard = RepeatGuard()
        self._shown_at = 0.0
        self._local_changes = 0  # bumped by each answer / undo: older server counts are stale
        self._lock = threading.RLock()
        self.outbox = AnswerOutbox(lambda: session.api, session.report)
        self._stop = threading.Event()
        gui = client.gui
        self.gui_task = gui.add_markdown("", visible=False)
        gui.add_markdown(
            "**Which clip shows the agent doing better?** Watch both clips (they loop), then "
            "answer with a button or its key. *Can't tell* when you cannot judge."
        )
        self.chooser = TaskChooser(client, feed, on_chosen=self._on_task_chosen)
        self.gui_counter = gui.add_markdown("")
        self.gui_trainer = gui.add_markdown("")
        self.gui_status = gui.add_markdown("*Fetching clips…*")
        self.gui_last = gui.add_markdown("", visible=False)
        self.gui_undo = gui.add_button(
            f"Undo last answer [{UNDO_KEY}]", icon=viser.Icon.ARROW_BACK_UP, visible=False
        )
        self.gui_heading = gui.add_html("", visible=False)
        self.gui_clip = gui.add_image(
            np.full((64, 140, 3), 255, dtype=np.uint8), format="jpeg", visible=False
        )
        # The answers come right under the clips, so a tall MuJoCo pair keeps them on screen.
        self.gui_answers = [
            gui.add_button(f"{label} [{key}]", color=colour) for _, label, key, colour in ANSWERS
        ]
        self.gui_frame = gui.add_slider("Frame", min=0, max=1, step=1, initial_value=0)
        self.gui_play = gui.add_button(_play_label(True), icon=viser.Icon.PLAYER_PAUSE)
        self.gui_speed = gui.add_button_group("Speed 1×", options=[f"{s:g}×" for s in SPEEDS])
        self.gui_failures = [
            gui.add_button(f"{side} clip is a failure", color="red", icon=viser.Icon.THUMB_DOWN)
            for side in SIDES
        ]
        self.history = AnswerHistory(client, session, feed, on_changed=self._poll_progress)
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
        self.gui_undo.on_click(self._on_undo)
        gui.add_command("Undo last answer", hotkey=UNDO_KEY).on_trigger(self._on_undo)
        self.gui_speed.on_click(self._on_speed)
        self.gui_frame.on_update(self._on_scrub)
        for side, button in enumerate(self.gui_failures):
            button.on_click(functools.partial(self._on_failure, side))

    def _on_answer(self, choice: Choice, _event: object) -> None:
        self.answer(choice, arrived=time.monotonic())

    def _on_play(self, _event: object) -> None:
        self.toggle_play()

    def _on_task_chosen(self) -> None:
        if self.current is not None and not self.feed.wanted(self.current.env, self.current.run):
            self._say_answered("The next pairs come from the task you chose.")

    def _on_undo(self, _event: object) -> None:
        self.undo()

    def _on_failure(self, side: int, _event: object) -> None:
        self.keep_as_failure(side)

    def _on_speed(self, event: viser.GuiEvent[viser.GuiButtonGroupHandle]) -> None:
        self.player.set_speed(_speed(event.target.value))
        self.gui_speed.label = f"Speed {event.target.value}"

    def _on_scrub(self, event: viser.GuiEvent[viser.GuiSliderHandle[int]]) -> None:
        if event.client is not None:  # a person dragged it (not the player moving it)
            self.player.seek(int(self.gui_frame.value))

    def start(self) -> None:
        self.player.start()
        self.history.start()
        threading.Thread(target=self._watch_progress, name="leopard-progress", daemon=True).start()
        self.refresh()

    def stop(self) -> None:
        self._stop.set()
        self.player.stop()
        self.history.stop()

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

    def answer(self, choice: Choice, *, arrived: float | None = None) -> None:
        """Send the answer with the seconds it took, then show the next pair at once.

        Args:
            choice: the answer.
            arrived: when the click or key press arrived (monotonic seconds); one within
                `REPEAT_SECONDS` of the previous answer is a repeat, and ignored.
        """
        arrived = time.monotonic() if arrived is None else arrived
        with self._lock:
            pair = self.current
            if pair is None or arrived < self._shown_at or not self.guard.accept(arrived):
                return  # a repeat, or a press meant for a pair already answered
            seconds = max(arrived - self._shown_at, 1e-3)
            self.current = None
            lease = None
            try:
                # lease_next: the reply carries the next lease (same env), saving a round trip;
                # not when another task was chosen meanwhile. An answer the server could not
                # take now is sent again in the background.
                task = self.feed.task
                same = self.feed.wanted(pair.env, pair.run)
                same = same and (task is None or task[0] == pair.env)
                reply = self.outbox.send(
                    PendingAnswer(pair.query_id, choice, seconds),
                    lease_next=same,
                    next_run=task[1] if task is not None and same else None,
                )
            except LeopardAPIError as error:
                if error.status_code != 409:
                    self.session.report(error)
                else:  # answered in another tab (the server keeps one answer per person)
                    refused = f"Pair #{pair.query_id} was not answered here: {error.detail}"
                    self._say_answered(refused)
            except Exception as error:
                self.session.report(error)
            else:
                lease = reply.next
                self.given.push(GivenAnswer(reply.id, pair.query_id, choice))
                self.answered += 1
                self.waiting = max(self.waiting - 1, 0)
                self._local_changes += 1
                said = CHOICE_LABELS[choice]
                self._say_answered(f"You answered pair #{pair.query_id}: *{said}*.")
            self._show_next(lease)
            self._update_counter()
        self.history.request_refresh()

    def undo(self) -> None:
        """Take back this page's last answer, unless a trainer has used it already."""
        with self._lock:
            api = self.session.api
            assert api is not None
            try:
                undone, message = self.given.undo(api)
            except Exception as error:
                self.session.report(error)
                return
            self._say_answered(message)
            if undone:
                self.answered = max(self.answered - 1, 0)
                self.waiting += 1
                self._local_changes += 1
                self._update_counter()
        self.history.request_refresh()

    def keep_as_failure(self, side: int) -> None:
        """Store the shown agent fragment on ``side`` (0 left, 1 right) as a negative demo."""
        pair, api = self.current, self.session.api
        if pair is None or api is None:
            return
        fragment = pair.fragments[side]
        note = f"failure seen in pair #{pair.query_id} ({SIDES[side].lower()} clip)"
        try:
            demo = api.demonstration_from_trajectory(
                fragment.trajectory_id,
                "negative",
                note=note,
                start=fragment.start,
                length=fragment.length,
            )
        except LeopardAPIError as error:
            self._say_answered(f"**Not stored as a failure:** {error.detail}")
            return
        except Exception as error:
            self.session.report(error)
            return
        self._say_answered(
            f"Stored the {SIDES[side].lower()} clip of pair #{pair.query_id} as negative "
            f"demonstration **#{demo.id}**. Now answer the pair as usual."
        )

    def _say_answered(self, text: str) -> None:
        with self.client.atomic():
            self.gui_last.content = text
            self.gui_last.visible = True
            self.gui_undo.visible = bool(self.given)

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
            empty = self.feed.empty
            status = nothing_to_label_text(self.progress, self.feed.task) if empty else ""
            self.gui_status.content = status
            return
        with self.client.atomic():
            self.current = pair
            self.player.load(len(pair.frames), pair.fps)
            self.gui_frame.max = max(len(pair.frames) - 1, 1)
            self.gui_heading.content = _heading(pair)
            self._show_frame(0)
            self._set_controls_visible(True)
            self.gui_status.content = ""
            self._show_task(pair.env)
        self._shown_at = time.monotonic()

    def _show_task(self, env_name: str) -> None:
        try:
            task = self.feed.env(env_name).task
        except Exception:
            task = ""  # the heading still names the env
        self.gui_task.content = f"**Your task ({env_name}):** {task}" if task else ""
        self.gui_task.visible = bool(task)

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
            *self.gui_failures,
        ]
        for handle in controls:
            handle.visible = visible

    # -- progress from the server ------------------------------------------------------------

    def _watch_progress(self) -> None:
        while not self._stop.is_set():
            self._poll_progress()
            self._stop.wait(PROGRESS_SECONDS)

    def _poll_progress(self) -> None:
        api = self.session.api
        if api is None:
            return
        pair = self.current
        changes = self._local_changes
        env = pair.env if pair is not None else None
        try:
            progress = fetch_progress(api, env=env, run=pair.run if pair is not None else None)
        except Exception as error:
            self.session.report(error)
            return
        with self._lock:
            self.progress = progress
            if changes == self._local_changes:  # no answer since the request: the counts hold
                self.answered, self.waiting = progress.answered, progress.waiting
            with self.client.atomic():
                self._update_counter()
                self.chooser.update(progress)
                self.gui_trainer.content = trainer_text(progress.run)
                if self.current is None and self.feed.empty:
                    self.gui_status.content = nothing_to_label_text(progress, self.feed.task)
            shown = self.current
            if shown is not None and shown is pair and shown.query_id in progress.recent:
                self._answered_elsewhere(shown)

    def _answered_elsewhere(self, pair: PreparedPair) -> None:
        """The pair on screen was answered in another tab or window: say so, show the next."""
        self.current = None
        self._say_answered(
            f"Pair #{pair.query_id} was answered in another tab or window (that answer "
            "counts); here is the next pair."
        )
        self._show_next()
        self._update_counter()
        self.history.request_refresh()

    def _update_counter(self) -> None:
        waiting = max(self.waiting, int(self.current is not None))
        self.gui_counter.content = counter_text(self.answered, waiting)


class _Showable(Protocol):
    visible: bool


def set_value(handle: Any, value: object) -> None:
    """Assign a GUI input's value (viser's generic handles confuse mypy's property check)."""
    handle.value = value


def _heading(pair: PreparedPair) -> str:
    """Captions "Left" and "Right", each centred over its clip, and the pair's env and run.

    The clip image is scaled to the panel's width, so the captions' widths are fractions of it.
    ``data-query`` names the query on screen, for tests and the latency benchmark.
    """
    total = 2 * pair.clip_width + GAP_PIXELS
    cell = f"width:{100 * pair.clip_width / total:.3f}%;text-align:center"
    gap = f"width:{100 * GAP_PIXELS / total:.3f}%"
    task = f"{pair.env}" + (f" · run {pair.run}" if pair.run else "")
    return (
        f'<div data-query="{pair.query_id}" style="padding:0 0.5em">'
        f'<div style="font-size:0.85em;color:#666">Pair #{pair.query_id} · {task}</div>'
        '<div style="display:flex;font-weight:700;font-size:1.1em">'
        f'<div style="{cell}">◀ Left clip</div><div style="{gap}"></div>'
        f'<div style="{cell}">Right clip ▶</div></div></div>'
    )


def _play_label(playing: bool) -> str:
    return f"{'Pause' if playing else 'Play'} [{PLAY_KEY}]"


def _speed(label: str) -> float:
    return float(label.rstrip("×"))
