"""The one array format for agent trajectories and uploaded demonstrations (`.npz`).

A trajectory of T transitions is an npz archive holding:

- ``observations``: ``[T + 1, *obs_shape]``; float32 for Box spaces, int64 ``[T + 1]`` for Discrete.
- ``actions``: ``[T, *act_shape]``; float32 for Box spaces, int64 ``[T]`` for Discrete.
- ``rewards`` (optional): ``[T]`` float, the ground-truth reward when the env knows it.
- ``render_<name>`` (optional, as the env declares): what re-renders any fragment later in
  another process without the policy. Per-step arrays have ``T + 1`` rows (MuJoCo ``render_qpos``
  and ``render_qvel``); episode constants have no step axis (LunarLander ``render_seed``).

The env's declaration (`EnvArraySpec`) travels with the env registration, so the server checks
uploads without importing gymnasium or the trainer.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Mapping
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, Field

RENDER_PREFIX = "render_"
# Bounds that keep every size a sane database integer (and refuse absurd specs up front).
MAX_HORIZON = 10_000_000
Dimension = Annotated[int, Field(ge=0, le=2**31 - 1)]


class ArrayFormatError(ValueError):
    """An npz archive does not match the env's declared format; the message says how."""


class SpaceSpec(BaseModel):
    """A gymnasium Box or Discrete space, as plain data."""

    kind: Literal["box", "discrete"]
    shape: list[Dimension] = Field(
        default_factory=list, max_length=16, description="Box shape; [] for Discrete"
    )
    n: int | None = Field(
        default=None, ge=1, le=2**31 - 1, description="number of actions/states (Discrete)"
    )
    low: float | None = Field(default=None, description="lowest finite bound of a Box, if any")
    high: float | None = Field(default=None, description="highest finite bound of a Box, if any")


class RenderArraySpec(BaseModel):
    """One ``render_<name>`` array: its trailing shape and whether it has a row per state."""

    shape: list[Dimension] = Field(default_factory=list, max_length=16)
    per_step: bool = True
    dtype: Literal["float", "int"] = "float"


class EnvArraySpec(BaseModel):
    """Everything needed to validate a trajectory of one environment."""

    observation_space: SpaceSpec
    action_space: SpaceSpec
    horizon: int = Field(ge=1, le=MAX_HORIZON)
    render_arrays: dict[str, RenderArraySpec] = Field(default_factory=dict)


def encode_npz(arrays: Mapping[str, np.ndarray]) -> bytes:
    """Serialise arrays to compressed npz bytes."""
    buffer = io.BytesIO()
    payload: dict[str, Any] = {k: np.asarray(v) for k, v in arrays.items()}
    np.savez_compressed(buffer, **payload)
    return buffer.getvalue()


def decode_npz(data: bytes) -> dict[str, np.ndarray]:
    """Read npz bytes without ever unpickling objects."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as archive:
            return {key: archive[key] for key in archive.files}
    except (ValueError, OSError, zipfile.BadZipFile, EOFError) as error:
        raise ArrayFormatError(f"not a readable .npz archive ({error})") from error


def _check_space(name: str, array: np.ndarray, space: SpaceSpec, rows: int) -> np.ndarray:
    if space.kind == "discrete":
        if not np.issubdtype(array.dtype, np.integer):
            raise ArrayFormatError(f"{name} must hold integers (Discrete space), got {array.dtype}")
        if array.shape != (rows,):
            raise ArrayFormatError(f"{name} must have shape [{rows}], got {list(array.shape)}")
        assert space.n is not None
        if array.size and (array.min() < 0 or array.max() >= space.n):
            low, high = array.min(), array.max()
            raise ArrayFormatError(f"{name} must lie in [0, {space.n}), got {low}..{high}")
        return array.astype(np.int64)
    expected = (rows, *space.shape)
    if not np.issubdtype(array.dtype, np.floating) and not np.issubdtype(array.dtype, np.integer):
        raise ArrayFormatError(f"{name} must hold numbers, got {array.dtype}")
    if array.shape != expected:
        raise ArrayFormatError(f"{name} must have shape {list(expected)}, got {list(array.shape)}")
    if not np.all(np.isfinite(array)):
        raise ArrayFormatError(f"{name} contains NaN or infinite values")
    return array.astype(np.float32)


def validate_trajectory(
    arrays: Mapping[str, np.ndarray], spec: EnvArraySpec
) -> dict[str, np.ndarray]:
    """Check a decoded trajectory against its env and return it in canonical dtypes.

    Raises:
        ArrayFormatError: naming the first problem found (missing or unknown key, shape, dtype,
            non-finite value, length beyond the horizon).
    """
    known = {"observations", "actions", "rewards"} | {RENDER_PREFIX + k for k in spec.render_arrays}
    unknown = sorted(set(arrays) - known)
    if unknown:
        raise ArrayFormatError(f"unknown arrays {unknown}; expected some of {sorted(known)}")
    for key in ("observations", "actions"):
        if key not in arrays:
            raise ArrayFormatError(f"missing array '{key}'")
    length = int(np.shape(arrays["actions"])[0]) if np.ndim(arrays["actions"]) else -1
    if length < 1:
        raise ArrayFormatError("actions must hold at least one step")
    if length > spec.horizon:
        raise ArrayFormatError(f"trajectory has {length} steps, beyond the horizon {spec.horizon}")
    out = {
        "observations": _check_space(
            "observations", np.asarray(arrays["observations"]), spec.observation_space, length + 1
        ),
        "actions": _check_space(
            "actions", np.asarray(arrays["actions"]), spec.action_space, length
        ),
    }
    if "rewards" in arrays:
        rewards = np.asarray(arrays["rewards"])
        if rewards.shape != (length,) or not np.issubdtype(rewards.dtype, np.number):
            shape = list(rewards.shape)
            raise ArrayFormatError(f"rewards must be numbers of shape [{length}], got {shape}")
        if not np.all(np.isfinite(rewards)):
            raise ArrayFormatError("rewards contains NaN or infinite values")
        out["rewards"] = rewards.astype(np.float64)
    for name, render in spec.render_arrays.items():
        key = RENDER_PREFIX + name
        if key not in arrays:
            continue
        array = np.asarray(arrays[key])
        expected = ((length + 1,) if render.per_step else ()) + tuple(render.shape)
        if array.shape != expected:
            got = list(array.shape)
            raise ArrayFormatError(f"{key} must have shape {list(expected)}, got {got}")
        kind = np.floating if render.dtype == "float" else np.integer
        if not (np.issubdtype(array.dtype, kind) or np.issubdtype(array.dtype, np.integer)):
            raise ArrayFormatError(f"{key} must hold {render.dtype} values, got {array.dtype}")
        if not np.all(np.isfinite(array)):
            raise ArrayFormatError(f"{key} contains NaN or infinite values")
        out[key] = array.astype(np.float64 if render.dtype == "float" else np.int64)
    return out
