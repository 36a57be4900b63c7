"""The UI's renderer: the environments' `render_fragment`, with MuJoCo fast enough to keep up.

MuJoCo on a machine without a GPU renders through software OpenGL, where shadows, reflections
and multisampling cost most of each frame (about 95 ms per 320x240 HalfCheetah frame with the
defaults). For a clip that a person watches at 240 pixels, a frame without them shows the body
just as clearly, in about 7 ms. The compiled model and its renderer are also kept between
fragments instead of being rebuilt for each. Other env families go to the environments' renderer.

Clips carry cues for judging progress (`webui.clip_cues`): CliffWalking the path walked so far,
MuJoCo a ground ruler and the fragment's start post.

Everything here runs on the `ClipRenderer`'s one worker thread: a MuJoCo renderer's OpenGL
context belongs to the thread that made it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

# Registers the leopard ids and points MuJoCo at headless EGL before anything imports it.
import trainer.envs  # noqa: F401
from trainer.envs.mujoco import TRACKING_CAMERA
from trainer.envs.ref import EnvRef
from trainer.envs.render import draw_mujoco_states, fit_offscreen_buffer, mujoco_model
from webui.clip_cues import add_ground_cues, draw_cliff_paths

MUJOCO_FAMILIES = ("HalfCheetah", "Ant")


def is_mujoco(env_id: str) -> bool:
    return any(family in env_id for family in MUJOCO_FAMILIES)


class FastRenderer:
    """A `RenderFunction` that keeps one MuJoCo model and renderer per env and frame size.

    Args:
        cues: draw the progress cues (False: exactly the environments' picture).
    """

    def __init__(self, *, cues: bool = True) -> None:
        self.cues = cues
        self._models: dict[str, Any] = {}
        self._renderers: dict[tuple[str, int, int], Any] = {}

    def __call__(
        self,
        env: EnvRef | str,
        arrays: Mapping[str, np.ndarray],
        start: int,
        length: int,
        *,
        width: int,
        height: int,
    ) -> np.ndarray:
        """Frames of states ``start .. start + length``: uint8 ``[length + 1, H, W, 3]``."""
        ref = EnvRef(env) if isinstance(env, str) else env
        if ref.is_generic or not is_mujoco(ref.id):
            from trainer.envs.render import render_fragment

            frames = render_fragment(ref, arrays, start, length, width=width, height=height)
            if self.cues and "CliffWalking" in ref.id:
                cells = np.asarray(arrays["observations"])[start : start + length + 1]
                frames = draw_cliff_paths(frames, [int(c) for c in cells.reshape(len(cells))])
            return frames
        return self._render_mujoco(ref.id, arrays, start, length, width, height)

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    def _model(self, env_id: str) -> Any:
        if env_id not in self._models:
            model = mujoco_model(env_id)
            model.vis.quality.offsamples = 0  # no multisampling: costly in software GL
            self._models[env_id] = model
        return self._models[env_id]

    def _renderer(self, env_id: str, width: int, height: int) -> Any:
        key = (env_id, width, height)
        if key not in self._renderers:
            import mujoco

            model = self._model(env_id)
            fit_offscreen_buffer(model, width, height)
            self._renderers[key] = mujoco.Renderer(model, height=height, width=width)
        return self._renderers[key]

    def _render_mujoco(
        self,
        env_id: str,
        arrays: Mapping[str, np.ndarray],
        start: int,
        length: int,
        width: int,
        height: int,
    ) -> np.ndarray:
        renderer = self._renderer(env_id, width, height)
        model = self._model(env_id)
        if not self.cues:
            return draw_mujoco_states(model, renderer, arrays, start, length, plain=True)
        return self._draw_with_cues(env_id, model, renderer, arrays, start, length)

    def _draw_with_cues(
        self,
        env_id: str,
        model: Any,
        renderer: Any,
        arrays: Mapping[str, np.ndarray],
        start: int,
        length: int,
    ) -> np.ndarray:
        """`draw_mujoco_states` (plain), with the ruler and start post added to each scene."""
        import mujoco

        qpos = np.asarray(arrays["render_qpos"]) if "render_qpos" in arrays else None
        if qpos is None or "render_qvel" not in arrays or start + length >= len(qpos):
            # The environments' renderer says what is missing or out of range.
            return draw_mujoco_states(model, renderer, arrays, start, length, plain=True)
        qvel = np.asarray(arrays["render_qvel"])
        xs = qpos[start : start + length + 1, 0]
        # Ant's free joint starts with (x, y); HalfCheetah's planar qpos with (x, z).
        start_y = float(qpos[start, 1]) if "Ant" in env_id else 0.0
        start_xy = (float(qpos[start, 0]), start_y)
        data = mujoco.MjData(model)
        frames = np.empty((length + 1, renderer.height, renderer.width, 3), dtype=np.uint8)
        for row, t in enumerate(range(start, start + length + 1)):
            data.qpos[:] = qpos[t]
            data.qvel[:] = qvel[t]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=TRACKING_CAMERA)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            add_ground_cues(renderer.scene, start_xy=start_xy, span=(xs.min(), xs.max()))
            renderer.render(out=frames[row])
        return frames
