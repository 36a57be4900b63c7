"""Re-render any recorded fragment from a trajectory's arrays alone (no policy, any process).

One function per paper env family: MuJoCo restores ``qpos``/``qvel`` and renders the tracking
camera with ``mujoco.Renderer``; Box2D resets with the recorded seed and replays the actions;
toy-text draws the recorded cells. Every other env goes by its trajectory's render arrays
(`trainer.envs.render_generic`: captured frames, MuJoCo state or replay), letterboxed to the
asked size. Kept simple and exact; callers add their own caching.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium
import numpy as np
from PIL import Image

from trainer.envs.defaults import env_defaults
from trainer.envs.ref import EnvRef

Frames = list[np.ndarray]


def render_fragment(
    env: EnvRef | str,
    arrays: Mapping[str, np.ndarray],
    start: int,
    length: int,
    *,
    width: int,
    height: int,
) -> np.ndarray:
    """Frames of the states ``start .. start + length`` of a recorded trajectory.

    Args:
        env: the env (an `EnvRef`, or a leopard env id).
        arrays: the trajectory in the npz format (``observations [T+1, ...]``,
            ``actions [T, ...]`` and the env's ``render_<name>`` arrays).
        start: index of the first state shown, ``0 <= start``.
        length: number of transitions shown, ``start + length <= T``.
        width: frame width in pixels.
        height: frame height in pixels.

    Returns:
        ``[length + 1, height, width, 3]`` uint8 RGB frames.

    Raises:
        ValueError: for an unknown env, a window outside the trajectory, a bad frame size or
            a missing array.
    """
    ref = EnvRef(env) if isinstance(env, str) else env
    if not ref.is_generic:
        env_defaults(ref.id)  # a clear error for unknown ids
    if width < 1 or height < 1:
        raise ValueError(f"width and height must be >= 1, got {width}x{height}")
    for key in ("observations", "actions"):
        if key not in arrays:
            raise ValueError(f"the trajectory has no '{key}' array")
    n_steps = len(arrays["actions"])
    if start < 0 or length < 0 or start + length > n_steps:
        raise ValueError(
            f"fragment [{start}, {start + length}] lies outside the trajectory's {n_steps} steps"
        )
    if ref.is_generic:
        from trainer.envs.render_generic import letterbox, render_generic

        frames = render_generic(ref, arrays, start, length, size=(width, height))
        return np.stack([letterbox(frame, width, height) for frame in frames])
    family = ref.id.split("/", 1)[1].split("-", 1)[0]
    frames = _RENDERERS[family](ref.id, arrays, start, length, width, height)
    return np.stack([_resize(frame, width, height) for frame in frames])


def _require(arrays: Mapping[str, np.ndarray], key: str) -> np.ndarray:
    if key not in arrays:
        raise ValueError(f"the trajectory has no '{key}' array, needed to render it")
    return np.asarray(arrays[key])


def _resize(frame: np.ndarray, width: int, height: int) -> np.ndarray:
    if frame.shape[:2] == (height, width):
        return frame
    image = Image.fromarray(frame).resize((width, height), Image.Resampling.BILINEAR)
    return np.asarray(image, dtype=np.uint8)


def mujoco_model(env_id: str) -> Any:
    """A freshly compiled MuJoCo model of a leopard MuJoCo env; the caller may change it."""
    env = gymnasium.make(env_id)
    try:
        return env.unwrapped.model  # type: ignore[attr-defined]
    finally:
        env.close()


def fit_offscreen_buffer(model: Any, width: int, height: int) -> None:
    """The off-screen buffer bounds the frame size; grow it to ``width`` x ``height``."""
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)


def draw_mujoco_states(
    model: Any,
    renderer: Any,
    arrays: Mapping[str, np.ndarray],
    start: int,
    length: int,
    *,
    plain: bool = False,
) -> np.ndarray:
    """Restore each recorded state and draw it from the tracking camera.

    Args:
        model: the env's compiled model (see `mujoco_model`).
        renderer: a ``mujoco.Renderer`` of ``model``.
        arrays: the trajectory, with ``render_qpos [T+1, nq]`` and ``render_qvel [T+1, nv]``.
        start, length: the states ``start .. start + length`` are drawn.
        plain: leave out shadows and reflections (most of a software-GL frame).

    Returns:
        ``[length + 1, renderer.height, renderer.width, 3]`` uint8 frames.
    """
    import mujoco

    from trainer.envs.mujoco import TRACKING_CAMERA

    qpos, qvel = _require(arrays, "render_qpos"), _require(arrays, "render_qvel")
    if start < 0 or length < 0 or start + length >= len(qpos):
        raise ValueError(
            f"fragment [{start}, {start + length}] lies outside the {len(qpos)} stored states"
        )
    data = mujoco.MjData(model)
    frames = np.empty((length + 1, renderer.height, renderer.width, 3), dtype=np.uint8)
    for row, t in enumerate(range(start, start + length + 1)):
        data.qpos[:] = qpos[t]
        data.qvel[:] = qvel[t]
        mujoco.mj_forward(model, data)  # kinematics of exactly this state
        renderer.update_scene(data, camera=TRACKING_CAMERA)
        if plain:
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        renderer.render(out=frames[row])
    return frames


def _render_mujoco(
    env_id: str,
    arrays: Mapping[str, np.ndarray],
    start: int,
    length: int,
    width: int,
    height: int,
) -> Frames:
    import mujoco

    model = mujoco_model(env_id)
    fit_offscreen_buffer(model, width, height)
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        return list(draw_mujoco_states(model, renderer, arrays, start, length))


def _render_box2d(
    env_id: str,
    arrays: Mapping[str, np.ndarray],
    start: int,
    length: int,
    width: int,
    height: int,
) -> Frames:
    seed = int(_require(arrays, "render_seed"))
    actions = np.asarray(arrays["actions"])
    env = gymnasium.make(env_id, render_mode="rgb_array")
    try:
        env.reset(seed=seed)
        # Every state is drawn, also those before the fragment: drawing ages the engine's
        # exhaust particles, so skipping frames would change the picture (not the dynamics).
        frames = [np.asarray(env.render())]
        for action in actions[: start + length]:
            env.step(int(action))
            frames.append(np.asarray(env.render()))
        return frames[start:]
    finally:
        env.close()


def _render_toy_text(
    env_id: str,
    arrays: Mapping[str, np.ndarray],
    start: int,
    length: int,
    width: int,
    height: int,
) -> Frames:
    from trainer.envs.cliff_walking import FixedHorizonCliffWalking

    cells = np.asarray(arrays["observations"])[start : start + length + 1]
    env = FixedHorizonCliffWalking(render_mode="rgb_array")
    try:
        frames = []
        for cell in cells:
            env.cell = int(cell)
            frames.append(env.render())
        return frames
    finally:
        env.close()


_Renderer = Callable[[str, Mapping[str, np.ndarray], int, int, int, int], Frames]
_RENDERERS: dict[str, _Renderer] = {
    "CliffWalking": _render_toy_text,
    "LunarLander": _render_box2d,
    "HalfCheetah": _render_mujoco,
    "Ant": _render_mujoco,
}
