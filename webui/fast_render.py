"""The UI's renderer: the environments' `render_fragment`, with MuJoCo fast enough to keep up.

MuJoCo on a machine without a GPU renders through software OpenGL, where shadows, reflections
and multisampling cost most of each frame (about 95 ms per 320x240 HalfCheetah frame with the
defaults). For a clip that a person watches at 240 pixels, a frame without them shows the body
just as clearly, in about 7 ms. The compiled model and its renderer are also kept between
fragments instead of being rebuilt for each. Other env families go to the environments' renderer.

Everything here runs on the `ClipRenderer`'s one worker thread: a MuJoCo renderer's OpenGL
context belongs to the thread that made it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

# Registers the leopard ids and points MuJoCo at headless EGL before anything imports it.
import trainer.envs  # noqa: F401
from trainer.envs.ref import EnvRef
from trainer.envs.render import draw_mujoco_states, fit_offscreen_buffer, mujoco_model

MUJOCO_FAMILIES = ("HalfCheetah", "Ant")


def is_mujoco(env_id: str) -> bool:
    return any(family in env_id for family in MUJOCO_FAMILIES)


class FastRenderer:
    """A `RenderFunction` that keeps one MuJoCo model and renderer per env and frame size."""

    def __init__(self) -> None:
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

            return render_fragment(ref, arrays, start, length, width=width, height=height)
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
        return draw_mujoco_states(self._model(env_id), renderer, arrays, start, length, plain=True)
