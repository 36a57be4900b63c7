"""The one array format for agent trajectories and uploaded demonstrations (`.npz`).

A trajectory of T transitions is an npz archive (one ``<name>.npy`` member per array) holding:

- ``observations``: ``[T + 1, *obs]`` and ``actions``: ``[T, *act]``, shaped and typed by the
  env's spaces (`SpaceSpec`), stored as:

  ======================  ====================  =================  ============================
  space                   element shape         stored dtype       values
  ======================  ====================  =================  ============================
  box, dtype ``float``    ``shape``             float32            finite
  box, dtype ``uint8``    ``shape`` (H, W, C)   uint8              0..255 (images)
  box, dtype ``int``      ``shape``             int64              any
  discrete ``n``          none: ``[T + 1]``     int64              0..n-1
  multi_discrete ``nvec`` ``[len(nvec)]``       int64              0..nvec[i]-1
  multi_binary ``shape``  ``shape``             int8               0 or 1
  ======================  ====================  =================  ============================

  Dict and Tuple observations are flattened into a float box by the trainer before upload.
- ``rewards`` (optional): ``[T]`` float64, the ground-truth reward when the env knows it.
- ``render_<name>`` (optional, as the env declares in ``render_arrays``): what re-renders any
  fragment later in another process without the policy. Per-step arrays have ``T + 1`` rows
  (MuJoCo ``render_qpos`` and ``render_qvel``); episode constants have no step axis (LunarLander
  ``render_seed``). Dtype ``float`` is stored float64, ``int`` int64, ``uint8`` uint8: captured
  frames are ``render_frames [T + 1, h, w, 3]`` uint8, deflate-compressed like every member.

Uploads are checked in two passes (`server.npz`): each member's ``.npy`` header (shape, dtype)
against the spec before anything is inflated, so a small archive that would inflate to gigabytes
is refused unread; then the values (range, finiteness). The env's declaration (`EnvArraySpec`)
travels with the env registration, so the server checks uploads without importing gymnasium.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, BeforeValidator, Field, StrictBool, model_validator

from server.npz import ArrayFormatError, Header, decode_npz

__all__ = [
    "ArrayFormatError",
    "EnvArraySpec",
    "RenderArraySpec",
    "SpaceSpec",
    "decode_npz",
    "encode_npz",
    "validate_headers",
    "validate_trajectory",
]

RENDER_PREFIX = "render_"
# Bounds that keep every size a sane database integer (and refuse absurd specs up front).
MAX_HORIZON = 10_000_000


def _not_bool(value: Any) -> Any:
    if isinstance(value, bool):
        raise ValueError("must be a number, not true or false")
    return value


# JSON numbers for request bodies: pydantic's lax mode would take true/false as 1/0, which the
# schema's "integer"/"number" refuses (and integral floats such as 3.0 stay valid integers).
NotBool = BeforeValidator(_not_bool)
Int = Annotated[int, NotBool]
Float = Annotated[float, NotBool]
Dimension = Annotated[int, Field(ge=0, le=2**31 - 1), NotBool]
Count = Annotated[int, Field(ge=1, le=2**31 - 1), NotBool]
# numpy dtype kinds: f float, i signed, u unsigned, b bool.
NUMBERS, INTEGERS = frozenset("fiu"), frozenset("iu")


class SpaceSpec(BaseModel):
    """A gymnasium Box, Discrete, MultiDiscrete or MultiBinary space, as plain data."""

    kind: Literal["box", "discrete", "multi_discrete", "multi_binary"]
    shape: list[Dimension] = Field(
        default_factory=list, max_length=16, description="Box or MultiBinary shape; [] otherwise"
    )
    dtype: Literal["float", "uint8", "int"] = Field(
        default="float", description="Box only: float (float32), uint8 (images HxWxC) or int"
    )
    n: Annotated[int, Field(ge=1, le=2**31 - 1), NotBool] | None = Field(
        default=None, description="number of actions/states (Discrete)"
    )
    nvec: list[Count] | None = Field(
        default=None, min_length=1, max_length=4096, description="MultiDiscrete sizes"
    )
    low: Float | None = Field(default=None, description="lowest finite bound of a Box, if any")
    high: Float | None = Field(default=None, description="highest finite bound of a Box, if any")

    @model_validator(mode="after")
    def _consistent(self) -> SpaceSpec:
        if (self.kind == "discrete") != (self.n is not None):
            raise ValueError("n is given for, and only for, a discrete space")
        if (self.kind == "multi_discrete") != (self.nvec is not None):
            raise ValueError("nvec is given for, and only for, a multi_discrete space")
        if self.kind != "box" and self.dtype != "float":
            raise ValueError(f"dtype {self.dtype!r} applies to box spaces only")
        if self.kind in ("discrete", "multi_discrete") and self.shape:
            raise ValueError(f"a {self.kind} space takes no shape")
        if self.kind == "multi_binary" and not self.shape:
            raise ValueError("a multi_binary space needs a shape, e.g. [4]")
        return self

    def element_shape(self) -> tuple[int, ...]:
        """The shape of one observation or action (no step axis)."""
        if self.kind == "discrete":
            return ()
        if self.kind == "multi_discrete":
            assert self.nvec is not None
            return (len(self.nvec),)
        return tuple(self.shape)

    def stored_dtype(self) -> np.dtype[Any]:
        if self.kind == "box":
            return np.dtype({"float": np.float32, "uint8": np.uint8, "int": np.int64}[self.dtype])
        return np.dtype(np.int8 if self.kind == "multi_binary" else np.int64)

    def accepted_kinds(self) -> frozenset[str]:
        if self.kind == "box":
            return NUMBERS if self.dtype == "float" else INTEGERS
        return INTEGERS | {"b"} if self.kind == "multi_binary" else INTEGERS


class RenderArraySpec(BaseModel):
    """One ``render_<name>`` array: its trailing shape and whether it has a row per state."""

    shape: list[Dimension] = Field(default_factory=list, max_length=16)
    per_step: StrictBool = True
    dtype: Literal["float", "int", "uint8"] = "float"

    def stored_dtype(self) -> np.dtype[Any]:
        return np.dtype({"float": np.float64, "int": np.int64, "uint8": np.uint8}[self.dtype])


class EnvArraySpec(BaseModel):
    """Everything needed to validate a trajectory of one environment."""

    observation_space: SpaceSpec
    action_space: SpaceSpec
    horizon: Int = Field(ge=1, le=MAX_HORIZON)
    render_arrays: dict[str, RenderArraySpec] = Field(default_factory=dict, max_length=64)


@dataclass(frozen=True)
class _Rule:
    """What one array must look like once the step count T is known."""

    shape: tuple[int, ...]
    kinds: frozenset[str]
    what: str  # words for the error message, e.g. "integers (Discrete space)"


def _rules(spec: EnvArraySpec, length: int) -> dict[str, _Rule]:
    def space(rows: int, space: SpaceSpec) -> _Rule:
        words = "integers (Discrete space)" if space.kind == "discrete" else "numbers"
        if space.kind != "discrete" and space.accepted_kinds() != NUMBERS:
            words = f"integers ({space.kind} space)"
        return _Rule((rows, *space.element_shape()), space.accepted_kinds(), words)

    rules = {
        "observations": space(length + 1, spec.observation_space),
        "actions": space(length, spec.action_space),
        "rewards": _Rule((length,), NUMBERS, "numbers"),
    }
    for name, render in spec.render_arrays.items():
        rows = (length + 1,) if render.per_step else ()
        kinds = NUMBERS if render.dtype == "float" else INTEGERS
        rules[RENDER_PREFIX + name] = _Rule((*rows, *render.shape), kinds, f"{render.dtype} values")
    return rules


def _check_names(names: set[str], spec: EnvArraySpec) -> None:
    known = {"observations", "actions", "rewards"} | {RENDER_PREFIX + k for k in spec.render_arrays}
    unknown = sorted(names - known)
    if unknown:
        raise ArrayFormatError(f"unknown arrays {unknown}; expected some of {sorted(known)}")
    for key in ("observations", "actions"):
        if key not in names:
            raise ArrayFormatError(f"missing array '{key}'")


def _length(actions_shape: tuple[int, ...], horizon: int) -> int:
    length = actions_shape[0] if actions_shape else -1
    if length < 1:
        raise ArrayFormatError("actions must hold at least one step")
    if length > horizon:
        raise ArrayFormatError(f"trajectory has {length} steps, beyond the horizon {horizon}")
    return length


def _check_layout(name: str, shape: tuple[int, ...], dtype: np.dtype[Any], rule: _Rule) -> None:
    if dtype.kind == "O":
        raise ArrayFormatError(
            f"{name} holds Python objects (dtype object); only numeric arrays are accepted"
        )
    if dtype.kind not in rule.kinds:
        raise ArrayFormatError(f"{name} must hold {rule.what}, got {dtype}")
    if shape != rule.shape:
        raise ArrayFormatError(f"{name} must have shape {list(rule.shape)}, got {list(shape)}")


def validate_headers(headers: Mapping[str, Header], spec: EnvArraySpec) -> int:
    """Check every member's declared shape and dtype against the spec; return the steps T.

    Runs before any array is inflated (see `server.npz.read_headers`).

    Raises:
        ArrayFormatError: naming the first member that does not fit.
    """
    _check_names(set(headers), spec)
    length = _length(headers["actions"].shape, spec.horizon)
    rules = _rules(spec, length)
    for name, header in headers.items():
        _check_layout(name, header.shape, header.dtype, rules[name])
    return length


def _check_values(name: str, array: np.ndarray, space: SpaceSpec) -> None:
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise ArrayFormatError(f"{name} contains NaN or infinite values")
    if not array.size:
        return
    if space.kind == "discrete":
        bound = np.full(array.shape, space.n)
    elif space.kind == "multi_discrete":
        bound = np.broadcast_to(np.asarray(space.nvec), array.shape)
    elif space.kind == "multi_binary":
        bound = np.full(array.shape, 2)
    elif space.dtype == "uint8":
        bound = np.full(array.shape, 256)
    else:
        return
    if array.min() < 0 or np.any(array >= bound):
        low, high = array.min(), array.max()
        limit = {"discrete": space.n, "multi_discrete": "nvec", "multi_binary": 2}.get(space.kind)
        raise ArrayFormatError(f"{name} must lie in [0, {limit or 256}), got {low}..{high}")


def _render_array(key: str, array: np.ndarray, render: RenderArraySpec) -> np.ndarray:
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        raise ArrayFormatError(f"{key} contains NaN or infinite values")
    if render.dtype == "uint8" and array.size and (array.min() < 0 or array.max() > 255):
        raise ArrayFormatError(f"{key} must lie in 0..255 (uint8 frames)")
    return array.astype(render.stored_dtype())


def validate_trajectory(
    arrays: Mapping[str, np.ndarray], spec: EnvArraySpec
) -> dict[str, np.ndarray]:
    """Check a decoded trajectory against its env and return it in canonical dtypes.

    Raises:
        ArrayFormatError: naming the first problem found (missing or unknown key, shape, dtype,
            out-of-range or non-finite value, length beyond the horizon).
    """
    arrays = {key: np.asarray(value) for key, value in arrays.items()}
    _check_names(set(arrays), spec)
    length = _length(arrays["actions"].shape, spec.horizon)
    rules = _rules(spec, length)
    for name, array in arrays.items():
        _check_layout(name, array.shape, array.dtype, rules[name])
    out: dict[str, np.ndarray] = {}
    for key, space in (("observations", spec.observation_space), ("actions", spec.action_space)):
        _check_values(key, arrays[key], space)
        out[key] = arrays[key].astype(space.stored_dtype())
    if "rewards" in arrays:
        if not np.all(np.isfinite(arrays["rewards"])):
            raise ArrayFormatError("rewards contains NaN or infinite values")
        out["rewards"] = arrays["rewards"].astype(np.float64)
    for name, render in spec.render_arrays.items():
        key = RENDER_PREFIX + name
        if key in arrays:
            out[key] = _render_array(key, arrays[key], render)
    return out


def slice_trajectory(
    arrays: Mapping[str, np.ndarray], spec: EnvArraySpec, *, start: int, length: int
) -> dict[str, np.ndarray]:
    """Steps ``start`` .. ``start + length`` of a validated trajectory, as a trajectory.

    Per-step arrays keep rows ``start .. start + length`` (observations and per-step render
    arrays one more); episode constants are kept whole.
    """
    out = {
        "observations": arrays["observations"][start : start + length + 1],
        "actions": arrays["actions"][start : start + length],
    }
    if "rewards" in arrays:
        out["rewards"] = arrays["rewards"][start : start + length]
    for name, render in spec.render_arrays.items():
        key = RENDER_PREFIX + name
        if key in arrays:
            out[key] = arrays[key][start : start + length + 1] if render.per_step else arrays[key]
    return out


def encode_npz(arrays: Mapping[str, np.ndarray]) -> bytes:
    """Serialise arrays to compressed npz bytes."""
    buffer = io.BytesIO()
    payload: dict[str, Any] = {k: np.asarray(v) for k, v in arrays.items()}
    np.savez_compressed(buffer, **payload)
    return buffer.getvalue()
