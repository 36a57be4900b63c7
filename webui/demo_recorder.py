"""Record a demonstration by playing the env in the browser, one key press per step.

For envs whose actions fit on the arrow keys (CliffWalking's four moves, LunarLander's four
engines, any env with at most four discrete actions), each arrow press steps the env (or a
chosen number of steps with the same action); the page shows the new state. "Keep" uploads
the episode so far as a positive or negative demonstration in the npz format, with the env's
render arrays, exactly as an uploaded file would be.
"""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np
import viser

from server.client import LeopardAPIError
from server.schemas import EnvPublic, Polarity
from trainer.envs.ref import EnvRef, env_of
from webui.clip_cues import draw_cliff_path
from webui.session import Session
from webui.viser_compat import HotkeyKey

ARROWS: tuple[HotkeyKey, ...] = ("arrowup", "arrowright", "arrowdown", "arrowleft")
POLARITIES: tuple[Polarity, ...] = ("positive", "negative")
ARROW_SIGNS = {"arrowup": "↑", "arrowright": "→", "arrowdown": "↓", "arrowleft": "←"}


@dataclass(frozen=True)
class KeyAction:
    """One arrow key and the discrete action it takes."""

    key: HotkeyKey
    action: int
    label: str


# CliffWalking: 0 up, 1 right, 2 down, 3 left. LunarLander: 0 nothing, 1 left engine, 2 main
# engine, 3 right engine.
KEY_MAPS: dict[str, tuple[KeyAction, ...]] = {
    "CliffWalking": (
        KeyAction("arrowup", 0, "move up"),
        KeyAction("arrowright", 1, "move right"),
        KeyAction("arrowdown", 2, "move down"),
        KeyAction("arrowleft", 3, "move left"),
    ),
    "LunarLander": (
        KeyAction("arrowup", 2, "fire the main engine"),
        KeyAction("arrowleft", 1, "fire the left engine"),
        KeyAction("arrowright", 3, "fire the right engine"),
        KeyAction("arrowdown", 0, "do nothing"),
    ),
}


def key_map(gym_id: str, action_space: gymnasium.Space[Any]) -> tuple[KeyAction, ...] | None:
    """The arrow keys for an env, or None when its actions do not fit on them."""
    for family, keys in KEY_MAPS.items():
        if family in gym_id:
            return keys
    if isinstance(action_space, gymnasium.spaces.Discrete) and action_space.n <= len(ARROWS):
        first = int(action_space.start)
        return tuple(
            KeyAction(key, first + i, f"action {first + i}")
            for i, key in enumerate(ARROWS[: int(action_space.n)])
        )
    return None


def key_map_text(keys: tuple[KeyAction, ...]) -> str:
    return " · ".join(f"**{ARROW_SIGNS[k.key]}** {k.label}" for k in keys)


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
    """The "Record by playing" folder of the demonstrations tab.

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
        self.keys: tuple[KeyAction, ...] = ()
        self._seed = np.random.default_rng()
        self._lock = threading.Lock()
        gui = client.gui
        self.gui_folder = gui.add_folder("Record a demonstration by playing")
        with self.gui_folder:
            self.gui_keys = gui.add_markdown("")
            self.gui_start = gui.add_button("Start recording", icon=viser.Icon.PLAYER_RECORD)
            self.gui_repeat = gui.add_number("Steps per key press", 1, min=1, max=50, step=1)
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
        self.gui_start.on_click(self._on_start)
        self.gui_discard.on_click(self._on_discard)
        for polarity, button in self.gui_keep.items():
            button.on_click(functools.partial(self._on_keep, polarity))
        for index, arrow in enumerate(ARROWS):
            command = gui.add_command(f"Record: arrow {ARROW_SIGNS[arrow]}", hotkey=arrow)
            command.on_trigger(functools.partial(self._on_arrow, index))

    def _on_start(self, _event: object) -> None:
        self.start()

    def _on_discard(self, _event: object) -> None:
        self.discard("*Recording discarded.*")

    def _on_keep(self, polarity: Polarity, _event: object) -> None:
        self.keep(polarity)

    def _on_arrow(self, index: int, _event: object) -> None:
        self.press(ARROWS[index])

    def describe_env(self, env: EnvPublic | None) -> None:
        """Show the key map for the chosen env (or why it cannot be played here)."""
        self.keys = ()
        if env is not None:
            try:
                with env_of(env).make() as probe:
                    self.keys = key_map(env.gym_id, probe.action_space) or ()
            except Exception as error:
                self.gui_keys.content = f"*This env cannot be played here: {error}*"
                self.gui_start.visible = False
                return
        playable = bool(self.keys)
        self.gui_start.visible = playable
        self.gui_keys.content = (
            "Play the env with the arrow keys, one step per press: " + key_map_text(self.keys)
            if playable
            else "*This env's actions do not fit on the arrow keys: upload a file instead.*"
        )

    def start(self) -> None:
        env = self.current_env()
        if env is None or not self.keys:
            return
        with self._lock:
            if self.recording is not None:
                self.recording.close()
            seed = int(self._seed.integers(2**31 - 1))
            self.recording = Recording(env_of(env), seed=seed)
            self._show()

    def press(self, key: HotkeyKey) -> None:
        """Step the recording with the action on ``key`` (repeated as chosen)."""
        with self._lock:
            recording = self.recording
            action = next((k.action for k in self.keys if k.key == key), None)
            if recording is None or action is None:
                return
            for _ in range(int(self.gui_repeat.value)):
                recording.step(action)
            self._show()

    def keep(self, polarity: Polarity) -> None:
        env, api = self.current_env(), self.session.api
        with self._lock:
            recording = self.recording
            if recording is None or env is None or api is None:
                return
            try:
                arrays = recording.arrays()
                note = f"played in the browser by {self.session.labeller}"
                demo = api.upload_demonstration(env.name, polarity, arrays, note=note)
            except (ValueError, LeopardAPIError) as error:
                detail = error.detail if isinstance(error, LeopardAPIError) else str(error)
                self.gui_state.content = f"**Not stored.** {detail}"
                return
            except Exception as error:
                self.session.report(error)
                return
        self.discard(f"Stored the recording as {polarity} demonstration **#{demo.id}**.")
        self.on_stored(f"**Stored** {polarity} demonstration **#{demo.id}** (played here).")

    def discard(self, message: str) -> None:
        with self._lock:
            if self.recording is not None:
                self.recording.close()
            self.recording = None
            with self.client.atomic():
                self.gui_state.content = message
                self.gui_frame.visible = False
                for button in (*self.gui_keep.values(), self.gui_discard):
                    button.visible = False

    def _show(self) -> None:
        recording = self.recording
        assert recording is not None
        over = " · **the episode is over**: keep it or discard it" if recording.over else ""
        with self.client.atomic():
            self.gui_frame.image = recording.frame()
            self.gui_frame.visible = True
            self.gui_state.content = (
                f"Recording: **{recording.length}** steps · return so far "
                f"**{recording.total_reward:g}**{over}"
            )
            for button in (*self.gui_keep.values(), self.gui_discard):
                button.visible = True
