"""Small envs for the any-environment tests: each exercises one path or one refusal."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from examples.reach import ReachTarget


class NoisyReach(ReachTarget):
    """ReachTarget whose moves are jittered by a generator seeded from the clock: a reset with
    the same seed does not reproduce the episode, so clips must be captured frames."""

    def __init__(self, render_mode: str | None = None) -> None:
        super().__init__(render_mode=render_mode)
        self._noise = np.random.default_rng()  # deliberately unseeded

    def step(self, action: np.int64) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._dot = (self._dot + self._noise.normal(0, 0.01, 2)).astype(np.float32)
        return super().step(action)


class NoFrames(ReachTarget):
    """Renders only for people at a screen: no ``rgb_array``."""

    metadata = {"render_modes": ["human"], "render_fps": 10}  # noqa: RUF012 (gymnasium API)


class TextObservations(gym.Env[str, np.int64]):
    """An observation space LEOPARD cannot learn from."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium API)

    def __init__(self, render_mode: str | None = None) -> None:
        self.observation_space = spaces.Text(8)
        self.action_space = spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        super().reset(seed=seed)
        return "a", {}

    def step(self, action: np.int64) -> Any:
        return "a", 0.0, False, False, {}


class DictGrid(gym.Env[dict[str, Any], np.ndarray]):
    """Dict observations (a Box and a Discrete part) and MultiDiscrete actions: the Box part
    moves by the first action part; reward for matching the Discrete part with the second."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium API)

    def __init__(self, render_mode: str | None = None) -> None:
        self.render_mode = render_mode
        self.observation_space = spaces.Dict(
            {"position": spaces.Box(-5, 5, (2,), np.float32), "colour": spaces.Discrete(3)}
        )
        self.action_space = spaces.MultiDiscrete([3, 3])
        self._position = np.zeros(2, np.float32)
        self._colour = 0

    def _observation(self) -> dict[str, Any]:
        return {"position": self._position.copy(), "colour": self._colour}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        super().reset(seed=seed)
        self._position = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        self._colour = int(self.np_random.integers(3))
        return self._observation(), {}

    def step(self, action: np.ndarray) -> Any:
        self._position = np.clip(self._position + (int(action[0]) - 1) * 0.5, -5, 5).astype(
            np.float32
        )
        reward = float(int(action[1]) == self._colour) - 0.1 * float(np.abs(self._position).sum())
        self._colour = int(self.np_random.integers(3))
        return self._observation(), reward, False, False, {}

    def render(self) -> np.ndarray:
        frame = np.zeros((32, 32, 3), np.uint8)
        frame[..., self._colour] = 200
        return frame


class PixelLamp(gym.Env[np.ndarray, np.ndarray]):
    """Image observations (uint8 16x16x3) and MultiBinary actions: switching on the lamps that
    are lit in the picture pays."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium API)

    def __init__(self, render_mode: str | None = None) -> None:
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0, 255, (16, 16, 3), np.uint8)
        self.action_space = spaces.MultiBinary(3)
        self._lit = np.zeros(3, np.int8)

    def _image(self) -> np.ndarray:
        image = np.zeros((16, 16, 3), np.uint8)
        image[..., :] = self._lit.astype(np.uint8) * 255
        return image

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        super().reset(seed=seed)
        self._lit = self.np_random.integers(0, 2, 3).astype(np.int8)
        return self._image(), {}

    def step(self, action: np.ndarray) -> Any:
        reward = float(np.sum(np.asarray(action) == self._lit))
        self._lit = self.np_random.integers(0, 2, 3).astype(np.int8)
        return self._image(), reward, False, False, {}

    def render(self) -> np.ndarray:
        return np.repeat(np.repeat(self._image(), 4, axis=0), 4, axis=1)
