"""The array format an env's trajectories take (`server.arrays.EnvArraySpec`)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from server.arrays import EnvArraySpec, RenderArraySpec, SpaceSpec
from trainer.envs.defaults import env_defaults
from trainer.envs.ref import EnvRef


def _box_dtype(space: spaces.Box) -> str:
    if space.dtype == np.uint8:
        return "uint8"
    return "int" if np.issubdtype(space.dtype, np.integer) else "float"


def space_spec(space: gymnasium.Space[Any]) -> SpaceSpec:
    """A Box, Discrete, MultiDiscrete or MultiBinary space as plain data.

    Raises:
        ValueError: for any other space, or a Discrete space not starting at 0.
    """
    if isinstance(space, spaces.Discrete):
        if int(space.start) != 0:
            raise ValueError(f"Discrete spaces must start at 0, got start={space.start}")
        return SpaceSpec(kind="discrete", n=int(space.n))
    if isinstance(space, spaces.MultiDiscrete):
        return SpaceSpec(kind="multi_discrete", nvec=[int(n) for n in np.ravel(space.nvec)])
    if isinstance(space, spaces.MultiBinary):
        return SpaceSpec(kind="multi_binary", shape=[int(n) for n in np.atleast_1d(space.n)])
    if isinstance(space, spaces.Box):
        low = space.low[np.isfinite(space.low)]
        high = space.high[np.isfinite(space.high)]
        return SpaceSpec(
            kind="box",
            shape=list(space.shape),
            dtype=_box_dtype(space),  # type: ignore[arg-type]
            low=float(low.min()) if low.size else None,
            high=float(high.max()) if high.size else None,
        )
    raise ValueError(
        f"only Box, Discrete, MultiDiscrete and MultiBinary spaces are supported, got {space}"
    )


def _render_array(value: np.ndarray, *, per_step: bool) -> RenderArraySpec:
    array = np.asarray(value)
    if array.dtype == np.uint8:
        return RenderArraySpec(shape=list(array.shape), per_step=per_step, dtype="uint8")
    if np.issubdtype(array.dtype, np.integer):
        return RenderArraySpec(shape=list(array.shape), per_step=per_step, dtype="int")
    return RenderArraySpec(shape=list(array.shape), per_step=per_step, dtype="float")


def env_horizon(env: EnvRef) -> int:
    """The fixed episode length: the paper's table, or the horizon an `EnvRef` carries.

    Raises:
        ValueError: for a plain id that is not a leopard env.
    """
    return env.horizon if env.horizon is not None else env_defaults(env.id).horizon


def array_spec(env: EnvRef) -> EnvArraySpec:
    """Build the spec of an env from its spaces, horizon and render contract.

    The render arrays are read off what the env actually reports on ``reset()``
    (``info["render_state"]`` per step, ``info["render_constants"]`` per episode), so the
    declaration cannot drift from the env.

    Raises:
        ValueError: for a plain env id that is not a leopard env.
    """
    horizon = env_horizon(env)
    instance = env.make()
    try:
        _, info = instance.reset(seed=0)
        render_arrays = {
            name: _render_array(value, per_step=True)
            for name, value in info.get("render_state", {}).items()
        }
        for name, value in info.get("render_constants", {}).items():
            render_arrays[name] = _render_array(value, per_step=False)
        return EnvArraySpec(
            observation_space=space_spec(instance.observation_space),
            action_space=space_spec(instance.action_space),
            horizon=horizon,
            render_arrays=render_arrays,
        )
    finally:
        instance.close()
