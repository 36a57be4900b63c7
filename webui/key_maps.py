"""Which arrow key takes which action when a person plays an env in the browser.

Envs whose actions fit on the four arrow keys can be played: CliffWalking's four moves,
LunarLander's four engines, and any env with at most four discrete actions (the arrows in
order). Played in real time, the env steps at a fixed rate with the last arrow pressed (it
keeps going until another arrow is pressed; viser reports key presses, not releases). Before
the first arrow an env with a "do nothing" action takes it (LunarLander falls); one without
(CliffWalking: every action moves) waits for the first arrow.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium

from webui.viser_compat import HotkeyKey

ARROWS: tuple[HotkeyKey, ...] = ("arrowup", "arrowright", "arrowdown", "arrowleft")
ARROW_SIGNS = {"arrowup": "↑", "arrowright": "→", "arrowdown": "↓", "arrowleft": "←"}
# Real-time steps per second: the env's own render_fps, capped so a person can follow and steer
# (CliffWalking 4, LunarLander 8 of its 50); 8 for an env that gives none.
MAX_REALTIME_RATE = 8.0
MAX_RATE_CHOICE = 30.0


@dataclass(frozen=True)
class KeyAction:
    """One arrow key and the discrete action it takes."""

    key: HotkeyKey
    action: int
    label: str


@dataclass(frozen=True)
class KeyMap:
    """The arrows of one env, and the action real-time play takes before the first arrow
    (None: it waits for one)."""

    keys: tuple[KeyAction, ...]
    idle: int | None = None

    def action_of(self, key: HotkeyKey) -> int | None:
        return next((k.action for k in self.keys if k.key == key), None)

    def label_of(self, action: int) -> str:
        return next(f"{ARROW_SIGNS[k.key]} {k.label}" for k in self.keys if k.action == action)

    def text(self) -> str:
        return " · ".join(f"**{ARROW_SIGNS[k.key]}** {k.label}" for k in self.keys)

    def idle_text(self) -> str:
        if self.idle is None:
            return "it waits for the first arrow (every action of this env moves)"
        return f"until the first arrow it takes *{self.label_of(self.idle)}*"


# CliffWalking: 0 up, 1 right, 2 down, 3 left. LunarLander: 0 nothing, 1 left engine, 2 main
# engine, 3 right engine.
KEY_MAPS: dict[str, KeyMap] = {
    "CliffWalking": KeyMap(
        (
            KeyAction("arrowup", 0, "move up"),
            KeyAction("arrowright", 1, "move right"),
            KeyAction("arrowdown", 2, "move down"),
            KeyAction("arrowleft", 3, "move left"),
        )
    ),
    "LunarLander": KeyMap(
        (
            KeyAction("arrowup", 2, "fire the main engine"),
            KeyAction("arrowleft", 1, "fire the left engine"),
            KeyAction("arrowright", 3, "fire the right engine"),
            KeyAction("arrowdown", 0, "do nothing"),
        ),
        idle=0,
    ),
}


def key_map(gym_id: str, action_space: gymnasium.Space[Any]) -> KeyMap | None:
    """The arrow keys for an env, or None when its actions do not fit on them."""
    for family, keys in KEY_MAPS.items():
        if family in gym_id:
            return keys
    if isinstance(action_space, gymnasium.spaces.Discrete) and action_space.n <= len(ARROWS):
        first = int(action_space.start)
        return KeyMap(
            tuple(
                KeyAction(key, first + i, f"action {first + i}")
                for i, key in enumerate(ARROWS[: int(action_space.n)])
            )
        )
    return None


def realtime_rate(metadata: dict[str, Any]) -> float:
    """Default real-time steps per second for an env with gymnasium ``metadata``."""
    fps = metadata.get("render_fps")
    if not isinstance(fps, int | float) or fps <= 0:
        return MAX_REALTIME_RATE
    return min(float(fps), MAX_REALTIME_RATE)
