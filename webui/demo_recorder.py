"""Record a demonstration by playing the env in the browser, step by step or in real time.

For envs whose actions fit on the arrow keys (`webui.key_maps`), a person plays one episode:
step by step, each arrow press steps the env (or a chosen number of steps with the same
action); in real time, the env steps at a fixed rate with the last arrow pressed, and Space
(or the button) pauses and resumes. The frames are drawn here, in the UI process, from the
env's own renderer. "Keep" uploads the episode so far as a positive or negative demonstration
in the npz format, with the env's render arrays, exactly as an uploaded file would be.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable

import numpy as np
import viser

from server.client import LeopardAPIError
from server.schemas import EnvPublic, Polarity
from trainer.envs.ref import EnvRef, env_of
from webui.clip_cues import draw_cliff_path
from webui.key_maps import (
    ARROW_SIGNS,
    ARROWS,
    MAX_RATE_CHOICE,
    MAX_REALTIME_RATE,
    KeyMap,
    key_map,
    realtime_rate,
)
from webui.labelling import set_value
from webui.play_clock import PlayClock
from webui.session import Session
from webui.viser_compat import HotkeyKey

POLARITIES: tuple[Polarity, ...] = ("positive", "negative")
MODES = ("step by step", "in real time")
STEP_BY_STEP, REAL_TIME = MODES


class Recording:
    """One episode played by a person: the env, and what it has recorded so far.

    Args:
        env: the env to play (made with ``render_mode="rgb_array"``).
        seed: the episode's seed.
    """

    def __init__(self, env: EnvRef, *, seed: int) -> None:
        self.env_id = env.id
        self._env = env.make(render_mode="rgb_array")
        observation, info = self._env.reset(seed=seed)
        self.observations: list[np.ndarray] = [np.asarray(observation)]
        self.actions: list[int] = []
        self.rewards: list[float] = []
        self._render: dict[str, list[np.ndarray]] = {
            key: [np.asarray(value)] for key, value in info.get("render_state", {}).items()
        }
        self._constants = {k: np.asarray(v) for k, v in info.get("render_constants", {}).items()}
        self.over = False

    @property
    def length(self) -> int:
        return len(self.actions)

    @property
    def total_reward(self) -> float:
        return float(sum(self.rewards))

    def step(self, action: int) -> None:
        """Take ``action``; after the episode ends, nothing more is recorded."""
        if self.over:
            return
        observation, reward, terminated, truncated, info = self._env.step(action)
        self.observations.append(np.asarray(observation))
        self.actions.append(int(action))
        self.rewards.append(float(reward))
        for key, value in info.get("render_state", {}).items():
            self._render.setdefault(key, []).append(np.asarray(value))
        self.over = bool(terminated or truncated)

    def frame(self) -> np.ndarray:
        """The env's picture of the current state (CliffWalking: with the path walked)."""
        frame = np.ascontiguousarray(self._env.render(), dtype=np.uint8)
        if "CliffWalking" in self.env_id:
            cells = [int(np.asarray(o).reshape(-1)[0]) for o in self.observations]
            frame = draw_cliff_path(frame, cells)
        return frame

    def arrays(self) -> dict[str, np.ndarray]:
        """The episode so far in the npz format (observations, actions, rewards, render_*)."""
        if not self.actions:
            raise ValueError("nothing recorded yet: press an arrow key to take a step")
        arrays = {
            "observations": np.stack(self.observations),
            "actions": np.asarray(self.actions, dtype=np.int64),
            "rewards": np.asarray(self.rewards, dtype=np.float64),
        }
        arrays |= {f"render_{k}": np.stack(v) for k, v in self._render.items()}
        arrays |= {f"render_{k}": v for k, v in self._constants.items()}
        return arrays

    def close(self) -> None:
        self._env.close()


class RecorderPanel:
    """The "Record a demonstration by playing" folder of the demonstrations tab.

    Args:
        client: the browser.
        session: its signed-in session.
        current_env: the env chosen in the tab (None before one is registered).
        on_stored: called with a message after a recording was stored.
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        session: Session,
        current_env: Callable[[], EnvPublic | None],
        on_stored: Callable[[str], None],
    ) -> None:
        self.client = client
        self.session = session
        self.current_env = current_env
        self.on_stored = on_stored
        self.recording: Recording | None = None
        self.keys: KeyMap | None = None
        self._seed = np.random.default_rng()
        self._lock = threading.Lock()
        # Real time only: the clock, the action each tick takes, and whether play is paused.
        self._clock: PlayClock | None = None
        self._action: int | None = None
        self._paused = False
        self._env_name: str | None = None  # the env of the recording
        self._build(client.gui)
        self._bind(client.gui)

    def _build(self, gui: viser.GuiApi) -> None:
        self.gui_folder = gui.add_folder("Record a demonstration by playing")
        with self.gui_folder:
            self.gui_keys = gui.add_markdown("")
            self.gui_mode = gui.add_dropdown("Play mode", options=MODES, initial_value=STEP_BY_STEP)
            self.gui_repeat = gui.add_number("Steps per key press", 1, min=1, max=50, step=1)
            self.gui_rate = gui.add_number(
                "Steps per second",
                MAX_REALTIME_RATE,
                min=1,
                max=MAX_RATE_CHOICE,
                step=1,
                visible=False,
            )
            self.gui_start = gui.add_button("Start recording", icon=viser.Icon.PLAYER_RECORD)
            self.gui_pause = gui.add_button(
                "Pause [space]", icon=viser.Icon.PLAYER_PAUSE, visible=False
            )
            self.gui_state = gui.add_markdown("")
            self.gui_frame = gui.add_image(
                np.full((64, 64, 3), 255, dtype=np.uint8), format="jpeg", visible=False
            )
            self.gui_keep = {
                polarity: gui.add_button(
                    f"Keep as {polarity} demo",
                    color="green" if polarity == "positive" else "red",
                    visible=False,
                )
                for polarity in POLARITIES
            }
            self.gui_discard = gui.add_button("Discard recording", color="gray", visible=False)

    def _bind(self, gui: viser.GuiApi) -> None:
        self.gui_mode.on_update(self._on_mode)
        self.gui_rate.on_update(self._on_rate)
        self.gui_start.on_click(self._on_start)
        self.gui_pause.on_click(self._on_pause)
        self.gui_discard.on_click(self._on_discard)
        for polarity, button in self.gui_keep.items():
            button.on_click(functools.partial(self._on_keep, polarity))
        for index, arrow in enumerate(ARROWS):
            command = gui.add_command(f"Record: arrow {ARROW_SIGNS[arrow]}", hotkey=arrow)
            command.on_trigger(functools.partial(self._on_arrow, index))
        gui.add_command("Record: pause / resume", hotkey="space").on_trigger(self._on_pause)

    def _on_mode(self, _event: object) -> None:
        self._describe_keys()

    def _on_rate(self, _event: object) -> None:
        with self._lock:
            if self._clock is not None:
                self._clock.set_rate(self._rate())
                self._show()

    def _on_start(self, _event: object) -> None:
        self.start()

    def _on_pause(self, _event: object) -> None:
        self.toggle_pause()

    def _on_discard(self, _event: object) -> None:
        self.discard("*Recording discarded.*")

    def _on_keep(self, polarity: Polarity, _event: object) -> None:
        self.keep(polarity)

    def _on_arrow(self, index: int, _event: object) -> None:
        self.press(ARROWS[index])

    @property
    def real_time(self) -> bool:
        return self.gui_mode.value == REAL_TIME

    def _rate(self) -> float:
        return min(max(float(self.gui_rate.value), 1.0), MAX_RATE_CHOICE)

    def describe_env(self, env: EnvPublic | None) -> None:
        """Show the key map for the chosen env (or why it cannot be played here); a recording
        of another env is discarded."""
        if self.recording is not None:
            if env is not None and env.name == self._env_name:
                return  # the same env (the list of envs changed): play on
            self.discard("*Recording discarded: another environment was chosen.*")
        self.keys = None
        if env is not None:
            try:
                with env_of(env).make() as probe:
                    self.keys = key_map(env.gym_id, probe.action_space)
                    set_value(self.gui_rate, realtime_rate(probe.metadata))
            except Exception as error:
                self.gui_keys.content = f"*This env cannot be played here: {error}*"
                self.gui_start.visible = False
                return
        self._describe_keys()

    def _describe_keys(self) -> None:
        keys = self.keys
        with self.client.atomic():
            self.gui_start.visible = keys is not None
            self.gui_repeat.visible = keys is not None and not self.real_time
            self.gui_rate.visible = keys is not None and self.real_time
            if keys is None:
                self.gui_keys.content = (
                    "*This env's actions do not fit on the arrow keys: upload a file instead.*"
                )
            elif self.real_time:
                self.gui_keys.content = (
                    "Play in real time: the env takes a step at the rate below with the last "
                    f"arrow pressed (it keeps going until another arrow; Space pauses), and "
                    f"{keys.idle_text()}: {keys.text()}"
                )
            else:
                self.gui_keys.content = (
                    f"Play the env with the arrow keys, one step per press: {keys.text()}"
                )

    def start(self) -> None:
        env, keys = self.current_env(), self.keys
        if env is None or keys is None:
            return
        with self._lock:
            self._stop_play()
            seed = int(self._seed.integers(2**31 - 1))
            recording = self.recording = Recording(env_of(env), seed=seed)
            self._env_name = env.name
            self._action, self._paused = keys.idle, False
            if self.real_time:
                tick = functools.partial(self._tick, recording)
                self._clock = PlayClock(tick, rate=self._rate(), name="leopard-play")
                self._clock.start()
            self.gui_mode.disabled = True
            self._show()

    def press(self, key: HotkeyKey) -> None:
        """Step by step: step with the action on ``key`` (repeated as chosen). In real time:
        make it the action of the coming ticks."""
        with self._lock:
            recording = self.recording
            action = self.keys.action_of(key) if self.keys is not None else None
            if recording is None or action is None:
                return
            if self._clock is not None:
                self._action = action
            else:
                for _ in range(int(self.gui_repeat.value)):
                    recording.step(action)
            self._show()

    def toggle_pause(self) -> None:
        """Real time: stop the clock's steps, or let them go on."""
        with self._lock:
            if self._clock is None or self.recording is None or self.recording.over:
                return
            self._paused = not self._paused
            self._show()

    def _tick(self, recording: Recording) -> bool:
        """One real-time step (the clock's thread); False once this recording is over."""
        with self._lock:
            if self.recording is not recording:
                return False
            if self._paused or self._action is None:
                return True
            recording.step(self._action)
            self._show()
            return not recording.over

    def keep(self, polarity: Polarity) -> None:
        env, api = self.current_env(), self.session.api
        with self._lock:
            recording = self.recording
            if recording is None or env is None or api is None:
                return
            self._paused = True  # what is stored is what the page shows; no step during it
            try:
                arrays = recording.arrays()
                note = f"played in the browser by {self.session.labeller}"
                demo = api.upload_demonstration(env.name, polarity, arrays, note=note)
            except (ValueError, LeopardAPIError) as error:
                detail = error.detail if isinstance(error, LeopardAPIError) else str(error)
                self._show()
                self.gui_state.content = f"**Not stored.** {detail}"
                return
            except Exception as error:
                self.session.report(error)
                return
        self.discard(f"Stored the recording as {polarity} demonstration **#{demo.id}**.")
        self.on_stored(f"**Stored** {polarity} demonstration **#{demo.id}** (played here).")

    def discard(self, message: str) -> None:
        with self._lock:
            self._stop_play()
            with self.client.atomic():
                self.gui_state.content = message
                self.gui_mode.disabled = False
                self.gui_frame.visible = False
                for button in (self.gui_pause, *self.gui_keep.values(), self.gui_discard):
                    button.visible = False

    def stop(self) -> None:
        """The browser is gone: stop the clock and close the env."""
        with self._lock:
            self._stop_play()

    def _stop_play(self) -> None:
        if self._clock is not None:
            self._clock.stop()
            self._clock = None
        if self.recording is not None:
            self.recording.close()
            self.recording = None

    def _show(self) -> None:
        recording = self.recording
        assert recording is not None
        real_time = self._clock is not None and not recording.over
        with self.client.atomic():
            self.gui_frame.image = recording.frame()
            self.gui_frame.visible = True
            self.gui_state.content = self._state_text(recording)
            self.gui_pause.visible = real_time
            self.gui_pause.label = "Resume [space]" if self._paused else "Pause [space]"
            for button in (*self.gui_keep.values(), self.gui_discard):
                button.visible = True

    def _state_text(self, recording: Recording) -> str:
        text = (
            f"Recording: **{recording.length}** steps · "
            f"return so far **{recording.total_reward:g}**"
        )
        if recording.over:
            return text + " · **the episode is over**: keep it or discard it"
        if self._clock is None or self.keys is None:
            return text
        if self._paused:
            return text + " · **paused** (Space resumes)"
        if self._action is None:
            return text + " · waiting for the first arrow"
        going = self.keys.label_of(self._action)
        return text + f" · in real time: **{going}**, {self._rate():g} steps/s"
