"""A small custom environment to teach LEOPARD end to end (README "Teach your own environment").

A dot on a 2-D table must reach a target. The observation is the dot's and the target's
position; the four actions move the dot a step left, right, down or up. Each step pays minus
the distance to the target, and reaching it ends the episode (LEOPARD turns that early end into
an absorbing state until the horizon). Frames are drawn with numpy alone.

Teach it with the synthetic oracle, from the repository root::

    leopard up --oracle --env examples.reach:ReachTarget --horizon 40 \\
        --task "move the dot onto the red target" --exit-when-trained
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

STEP = 0.1  # distance the dot moves per step
REACHED = 0.1  # the episode ends this close to the target
MOVES = np.array([[-STEP, 0.0], [STEP, 0.0], [0.0, -STEP], [0.0, STEP]], dtype=np.float32)
FRAME = 96  # frames are FRAME x FRAME pixels


class ReachTarget(gym.Env[np.ndarray, np.int64]):
    """Move the dot onto the target (module docstring).

    Args:
        render_mode: None or ``"rgb_array"``.
        size: half the table's width; positions lie in ``[-size, size]^2``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}  # noqa: RUF012 (gymnasium API)

    def __init__(self, render_mode: str | None = None, size: float = 1.0) -> None:
        if size <= 0:
            raise ValueError(f"size must be > 0, got {size}")
        self.render_mode = render_mode
        self.size = float(size)
        self.observation_space = spaces.Box(-self.size, self.size, shape=(4,), dtype=np.float32)
        self.action_space = spaces.Discrete(len(MOVES))
        self._dot = np.zeros(2, dtype=np.float32)
        self._target = np.zeros(2, dtype=np.float32)

    def _observation(self) -> np.ndarray:
        return np.concatenate([self._dot, self._target]).astype(np.float32)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self._dot = self.np_random.uniform(-self.size, self.size, 2).astype(np.float32)
        self._target = self.np_random.uniform(-self.size, self.size, 2).astype(np.float32)
        return self._observation(), {}

    def step(self, action: np.int64) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        moved = self._dot + MOVES[int(action)]
        self._dot = np.clip(moved, -self.size, self.size).astype(np.float32)
        distance = float(np.linalg.norm(self._dot - self._target))
        return self._observation(), -distance, distance < REACHED, False, {}

    def render(self) -> np.ndarray:
        frame = np.full((FRAME, FRAME, 3), 245, dtype=np.uint8)
        for position, colour, radius in (
            (self._target, (220, 40, 40), 6),
            (self._dot, (30, 30, 30), 4),
        ):
            centre = (position / self.size + 1) / 2 * (FRAME - 1)
            rows, cols = np.ogrid[:FRAME, :FRAME]
            disc = (rows - (FRAME - 1 - centre[1])) ** 2 + (cols - centre[0]) ** 2 <= radius**2
            frame[disc] = colour
        return frame
