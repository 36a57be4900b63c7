"""Any gymnasium env as LEOPARD needs it: a fixed horizon, flat observations, a render record.

`make_fixed_horizon` builds, around ``gymnasium.make(id, max_episode_steps=horizon, **kwargs)``:

1. `FlattenObservation` for Dict and Tuple observations (the reward model and the agent see
   one flat Box; Discrete parts become one-hot);
2. `FixedHorizon`: every episode lasts exactly ``horizon`` steps. The paper compares returns of
   equally long trajectories, and a learnt reward that is positive (or negative) everywhere
   would otherwise reward (or punish) merely surviving; so when the env terminates early, the
   episode carries on in an absorbing state: the final observation repeats, the true reward is
   0, and actions change nothing (as the paper does for LunarLander, Appendix C). With
   ``terminate_early`` the episode instead ends at the real termination, and the step's info
   says how many absorbing steps were left (``absorbed_steps``) and which action stands for
   them (``absorbing_action``): the trainer pads the recorded trajectory to the horizon and pays
   the agent the absorbed tail's learnt reward at once (`trainer.rollout`,
   `trainer.reward_wrapper`), so no agent step is spent in the absorbing state;
3. a recorder for the env's `RenderPath`, following the render contract of `trainer.envs`
   (``info["render_state"]`` per step, ``info["render_constants"]`` per episode):

   - ``render_state``: the env reports its own render state (the contract), nothing is added;
   - ``mujoco_state``: `RecordMujocoState` records ``qpos``, ``qvel`` (and ``act``,
     ``mocap_pos``, ``mocap_quat`` where the model has them);
   - ``replay``: `RecordEpisodeSeed` resets every episode with an explicit seed, recorded as
     the constant ``seed``; resetting with it and replaying the actions reproduces the episode;
   - ``frames``: `RecordFrames` keeps each state's frame, downscaled to fit
     `CAPTURED_FRAME_SIZE` pixels (``render_frames [T + 1, h, w, 3]`` uint8, deflate-compressed
     in the npz like every array). Only for envs that can do none of the above: rendering every
     step costs rollout time.

A trajectory's render arrays say which path drew it (`trainer.envs.render`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from PIL import Image

from trainer.envs.ref import EnvRef
from trainer.envs.seeding import EpisodeSeeds

CAPTURED_FRAME_SIZE = 160  # the longest side of a captured frame, in pixels


class FixedHorizon(gym.Wrapper[Any, Any, Any, Any]):
    """Episodes of exactly ``horizon`` steps; an early end becomes an absorbing state.

    After the inner env terminates (or truncates before the horizon), each further step returns
    the final observation again with reward 0 and ``info["absorbed"] = True``, without stepping
    the inner env; the episode truncates at step ``horizon``.

    With ``terminate_early``, that step terminates the episode instead, its info carrying
    ``absorbed_steps`` (the absorbing steps left to the horizon, >= 1) and
    ``absorbing_action`` (`absorbing_action` of the action space), for whoever stands in for
    the absorbed tail.
    """

    def __init__(
        self, env: gym.Env[Any, Any], horizon: int, *, terminate_early: bool = False
    ) -> None:
        super().__init__(env)
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        self.horizon = horizon
        self.terminate_early = terminate_early
        self._steps = 0
        self._final: Any = None
        self._final_render: dict[str, np.ndarray] = {}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        self._steps, self._final, self._final_render = 0, None, {}
        return self.env.reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        self._steps += 1
        truncated = self._steps >= self.horizon
        if self._final is not None:
            info = {"absorbed": True, "render_state": self._final_render}
            return self._final, 0.0, False, truncated, info
        observation, reward, terminated, inner_truncated, info = self.env.step(action)
        ended_early = (terminated or inner_truncated) and not truncated
        if ended_early and self.terminate_early:
            tail = {
                "absorbed_steps": self.horizon - self._steps,
                "absorbing_action": absorbing_action(self.action_space),
            }
            return observation, reward, True, False, {**info, **tail}
        if ended_early:
            self._final = observation
            state = info.get("render_state")
            self._final_render = dict(state) if isinstance(state, Mapping) else {}
        return observation, reward, False, truncated, info

    @property
    def absorbed(self) -> bool:
        """Whether the inner episode has ended and the absorbing state holds."""
        return self._final is not None


def absorbing_action(space: gym.Space[Any]) -> np.ndarray:
    """The action that stands for every step in the absorbing state when its steps are not
    taken (`FixedHorizon` with ``terminate_early``): one fixed action, so the learnt reward
    of the absorbed tail depends on the final state alone. Zero, or the nearest valid value:
    a Box's zero clipped into its bounds, a Discrete's first action."""
    if isinstance(space, spaces.Discrete):
        return np.asarray(space.start, dtype=space.dtype)
    if isinstance(space, spaces.Box):
        return np.clip(np.zeros(space.shape), space.low, space.high).astype(space.dtype)
    if isinstance(space, spaces.MultiDiscrete | spaces.MultiBinary):
        return np.zeros(space.shape, dtype=space.dtype)
    raise ValueError(f"no absorbing action for the action space {space}")


class RecordMujocoState(gym.Wrapper[Any, Any, Any, Any]):
    """Adds the MuJoCo state of every step to the infos (any gymnasium MuJoCo env)."""

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        return observation, {**info, "render_state": self._state(), "render_constants": {}}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        return observation, reward, terminated, truncated, {**info, "render_state": self._state()}

    def _state(self) -> dict[str, np.ndarray]:
        return mujoco_state(self.env.unwrapped)


def mujoco_state(env: Any) -> dict[str, np.ndarray]:
    """What drawing a MuJoCo env's current state needs: positions and velocities, plus
    actuator activations and mocap bodies where the model has them."""
    data, model = env.data, env.model
    state = {"qpos": data.qpos.copy(), "qvel": data.qvel.copy()}
    if model.na:
        state["act"] = data.act.copy()
    if model.nmocap:
        state["mocap_pos"] = data.mocap_pos.copy()
        state["mocap_quat"] = data.mocap_quat.copy()
    return state


class RecordEpisodeSeed(gym.Wrapper[Any, Any, Any, Any]):
    """Resets every episode with an explicit seed and records it as the constant ``seed``.

    The seed given to `reset` seeds the episode seeds that follow it, so a seeded vector env
    stays reproducible.
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        self._episode_seeds = EpisodeSeeds()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        episode_seed = self._episode_seeds.next(seed)
        observation, info = self.env.reset(seed=episode_seed, options=options)
        constants = {"seed": np.asarray(episode_seed, dtype=np.int64)}
        return observation, {**info, "render_state": {}, "render_constants": constants}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        return observation, reward, terminated, truncated, {**info, "render_state": {}}


def downscale(frame: np.ndarray, longest_side: int = CAPTURED_FRAME_SIZE) -> np.ndarray:
    """``frame`` (uint8 ``[H, W, 3]``) shrunk so its longest side is at most ``longest_side``."""
    frame = np.asarray(frame, dtype=np.uint8)[..., :3]
    height, width = frame.shape[:2]
    scale = longest_side / max(height, width)
    if scale >= 1:
        return frame
    size = (max(1, round(width * scale)), max(1, round(height * scale)))
    return np.asarray(Image.fromarray(frame).resize(size, Image.Resampling.BILINEAR))


class RecordFrames(gym.Wrapper[Any, Any, Any, Any]):
    """Records each state's frame (downscaled) as ``render_state["frames"]``.

    The inner env must have been made with ``render_mode="rgb_array"``.
    """

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        observation, info = self.env.reset(seed=seed, options=options)
        return observation, {**info, "render_state": self._frame(), "render_constants": {}}

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        return observation, reward, terminated, truncated, {**info, "render_state": self._frame()}

    def _frame(self) -> dict[str, np.ndarray]:
        return {"frames": downscale(np.asarray(self.env.render()))}


def needs_flattening(space: gym.Space[Any]) -> bool:
    return isinstance(space, spaces.Dict | spaces.Tuple)


def make_fixed_horizon(
    env: EnvRef, *, terminate_early: bool = False, **extra: Any
) -> gym.Env[Any, Any]:
    """The wrapped env of the module docstring; ``terminate_early`` goes to `FixedHorizon`,
    ``extra`` (e.g. ``render_mode``) to the env."""
    assert env.horizon is not None and env.render_path is not None
    if env.render_path == "frames":
        extra.setdefault("render_mode", "rgb_array")
    inner = gym.make(env.id, max_episode_steps=env.horizon, **{**env.kwargs, **extra})
    if needs_flattening(inner.observation_space):
        inner = gym.wrappers.FlattenObservation(inner)
    wrapped: gym.Env[Any, Any] = FixedHorizon(inner, env.horizon, terminate_early=terminate_early)
    if env.render_path == "mujoco_state":
        wrapped = RecordMujocoState(wrapped)
    elif env.render_path == "replay":
        wrapped = RecordEpisodeSeed(wrapped)
    elif env.render_path == "frames":
        wrapped = RecordFrames(wrapped)
    return wrapped
