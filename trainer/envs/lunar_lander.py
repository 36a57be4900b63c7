"""LunarLander with a fixed horizon: game over and landing become absorbing (Appendix C).

Gymnasium's ``LunarLander-v3`` (the paper used v2) terminates with -100 when the lander crashes
or flies off the screen (``game_over`` or ``|x| >= 1``) and with +100 when it comes to rest
(the body falls asleep). Here the episode carries on instead: from the step on which gymnasium
would terminate, the lander is frozen (no more physics, the observation repeats) and that step
and every following one pays ``-1`` (crashed) or ``+1`` (landed). Every other step pays
gymnasium's shaped reward. The registration truncates episodes at the horizon (250).

Re-rendering: each episode is reset with an explicit seed, recorded as the episode constant
``info["render_constants"]["seed"]``; resetting with that seed and replaying the actions
reproduces the episode exactly, so no per-step render state is needed.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.box2d.lunar_lander import LunarLander

from trainer.envs.seeding import EpisodeSeeds

CRASHED_REWARD = -1.0
LANDED_REWARD = 1.0


class FixedHorizonLunarLander(gym.Wrapper[np.ndarray, int, np.ndarray, int]):
    """The paper's LunarLander (module docstring).

    Args:
        render_mode: None or ``"rgb_array"``.
        **lander_kwargs: passed to gymnasium's ``LunarLander`` (e.g. ``enable_wind``).
    """

    metadata = LunarLander.metadata

    def __init__(self, render_mode: str | None = None, **lander_kwargs: Any) -> None:
        super().__init__(LunarLander(render_mode=render_mode, **lander_kwargs))
        self._episode_seeds = EpisodeSeeds()
        self._outcome: float | None = None  # CRASHED_REWARD or LANDED_REWARD once over
        self._last_observation: np.ndarray | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset with ``seed``, or with a fresh seed drawn from the last seed given."""
        episode_seed = self._episode_seeds.next(seed)
        observation, info = self.env.reset(seed=episode_seed, options=options)
        self._outcome = None
        self._last_observation = observation
        info = {
            **info,
            "render_state": {},
            "render_constants": {"seed": np.asarray(episode_seed, dtype=np.int64)},
        }
        return observation, info

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._last_observation is None:
            raise RuntimeError("call reset() before step()")
        if self._outcome is not None:
            return self._last_observation, self._outcome, False, False, {"render_state": {}}
        observation, reward, terminated, truncated, info = self.env.step(action)
        if terminated:
            landed = not self.env.unwrapped.lander.awake  # type: ignore[attr-defined]
            self._outcome = LANDED_REWARD if landed else CRASHED_REWARD
            reward = self._outcome
        self._last_observation = observation
        return observation, float(reward), False, truncated, {**info, "render_state": {}}

    @property
    def outcome(self) -> str | None:
        """``"crashed"``, ``"landed"`` or ``None`` while the lander is still flying."""
        if self._outcome is None:
            return None
        return "landed" if self._outcome == LANDED_REWARD else "crashed"
