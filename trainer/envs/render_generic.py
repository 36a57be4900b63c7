"""Re-rendering fragments of envs beyond the paper's five (see `trainer.envs.generic`).

The trajectory's render arrays say which path drew it: ``render_frames`` (captured frames),
``render_qpos`` (MuJoCo state) or ``render_seed`` (deterministic replay). Each path draws the
same frames in any process; replay checks every replayed observation against the recorded one
and raises `ReplayMismatch` when the env did not reproduce the episode.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from PIL import Image

from trainer.envs.ref import EnvRef

BACKGROUND = 255  # letterbox colour: the page's white


class ReplayMismatch(ValueError):
    """Replaying the recorded actions from the recorded seed did not reproduce the episode."""


def _require(arrays: Mapping[str, np.ndarray], key: str) -> np.ndarray:
    if key not in arrays:
        raise ValueError(f"the trajectory has no '{key}' array, needed to render it")
    return np.asarray(arrays[key])


def letterbox(frame: np.ndarray, width: int, height: int) -> np.ndarray:
    """``frame`` scaled to fit ``width`` x ``height`` without distortion, centred on white."""
    frame = np.asarray(frame, dtype=np.uint8)[..., :3]
    if frame.shape[:2] == (height, width):
        return frame
    scale = min(width / frame.shape[1], height / frame.shape[0])
    size = (max(1, round(frame.shape[1] * scale)), max(1, round(frame.shape[0] * scale)))
    image = Image.fromarray(frame).resize(size, Image.Resampling.BILINEAR)
    out = np.full((height, width, 3), BACKGROUND, dtype=np.uint8)
    top, left = (height - size[1]) // 2, (width - size[0]) // 2
    out[top : top + size[1], left : left + size[0]] = np.asarray(image)
    return out


def render_generic(
    env: EnvRef, arrays: Mapping[str, np.ndarray], start: int, length: int, *, size: tuple[int, int]
) -> list[np.ndarray]:
    """Frames of states ``start .. start + length`` by the trajectory's path; MuJoCo draws them
    at ``size`` (width, height), the other paths at the env's own size."""
    if "render_frames" in arrays:
        return list(np.asarray(arrays["render_frames"])[start : start + length + 1])
    if "render_qpos" in arrays:
        return render_mujoco_state(env, arrays, start, length, size=size)
    if "render_seed" in arrays:
        return replay(env, arrays, start, length)
    raise ValueError(
        f"the trajectory of {env.id} has none of render_frames, render_qpos, render_seed: "
        "nothing to draw its clips from"
    )


def _make_rendering(env: EnvRef, **size: int) -> Any:
    try:
        return env.make(render_mode="rgb_array", **size)
    except TypeError:  # an env without width/height arguments renders at its own size
        return env.make(render_mode="rgb_array")


def render_mujoco_state(
    env: EnvRef,
    arrays: Mapping[str, np.ndarray],
    start: int,
    length: int,
    *,
    size: tuple[int, int] | None = None,
) -> list[np.ndarray]:
    """Restore each recorded MuJoCo state and draw it with the env's own camera, at ``size``
    (width, height; None: the env's default)."""
    import mujoco

    qpos = _require(arrays, "render_qpos")
    if start + length >= len(qpos):
        raise ValueError(
            f"fragment [{start}, {start + length}] lies outside the {len(qpos)} stored states"
        )
    dimensions = {} if size is None else {"width": size[0], "height": size[1]}
    instance = _make_rendering(env, **dimensions)
    try:
        # gymnasium renders only after a reset, and places a free camera without a configured
        # look-at point from the bodies' positions at the first render: drawing the seed-0
        # initial state first puts it in the same place in every process.
        instance.reset(seed=0)
        instance.render()
        inner = instance.unwrapped
        model, data = inner.model, inner.data
        frames = []
        for t in range(start, start + length + 1):
            data.qpos[:] = qpos[t]
            data.qvel[:] = _require(arrays, "render_qvel")[t]
            if "render_act" in arrays:
                data.act[:] = arrays["render_act"][t]
            if "render_mocap_pos" in arrays:
                data.mocap_pos[:] = arrays["render_mocap_pos"][t]
                data.mocap_quat[:] = arrays["render_mocap_quat"][t]
            mujoco.mj_forward(model, data)  # kinematics of exactly this state
            frames.append(np.asarray(instance.render()).copy())
        return frames
    finally:
        instance.close()


def _same(reached: Any, recorded: np.ndarray) -> bool:
    """The replayed observation, stored as the recorded one was, equals it."""
    replayed = np.asarray(reached).astype(recorded.dtype)
    return replayed.shape == recorded.shape and np.array_equal(replayed, recorded)


def replay(
    env: EnvRef, arrays: Mapping[str, np.ndarray], start: int, length: int
) -> list[np.ndarray]:
    """Reset with the recorded seed, replay the actions, draw states ``start ..``.

    Raises:
        ReplayMismatch: an observation on the way differs from the recorded one.
    """
    seed = int(_require(arrays, "render_seed"))
    observations = _require(arrays, "observations")
    actions = _require(arrays, "actions")
    instance = _make_rendering(env)
    try:
        observation, _ = instance.reset(seed=seed)
        frames = []
        for t in range(start + length + 1):
            if not _same(observation, observations[t]):
                raise ReplayMismatch(
                    f"replaying {env.id} from seed {seed} diverged from the recorded "
                    f"observations at step {t}: the env does not replay deterministically"
                )
            # Every state is drawn, also those before the fragment: drawing may age what the
            # picture shows (BipedalWalker's lidar, LunarLander's exhaust), not the dynamics.
            frame = np.asarray(instance.render()).copy()
            if t >= start:
                frames.append(frame)
            if t < start + length:
                observation, *_ = instance.step(actions[t])
        return frames
    finally:
        instance.close()
