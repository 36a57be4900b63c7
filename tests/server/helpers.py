"""Small builders shared by the server tests: a toy env and trajectories that fit it."""

from __future__ import annotations

import uuid
from typing import TypeVar

import numpy as np

from server.arrays import EnvArraySpec, RenderArraySpec, SpaceSpec
from server.client import LeopardClient

HORIZON = 50
T = TypeVar("T")
SPEC = EnvArraySpec(
    observation_space=SpaceSpec(kind="box", shape=[3]),
    action_space=SpaceSpec(kind="discrete", n=4),
    horizon=HORIZON,
    render_arrays={
        "qpos": RenderArraySpec(shape=[2]),
        "seed": RenderArraySpec(per_step=False, dtype="int"),
    },
)


def new_env(trainer: LeopardClient, *, fragment_length: int = 8) -> str:
    """Register a fresh env with a unique name and return the name."""
    name = f"test/Toy-{uuid.uuid4().hex[:8]}-v0"
    trainer.create_env(name, SPEC, fragment_length=fragment_length, gym_id="Toy-v0")
    return name


def trajectory(steps: int = 20, *, seed: int = 0) -> dict[str, np.ndarray]:
    """Arrays of ``steps`` transitions matching `SPEC` (observations [T+1, 3], actions [T])."""
    rng = np.random.default_rng(seed)
    return {
        "observations": rng.normal(size=(steps + 1, 3)).astype(np.float32),
        "actions": rng.integers(0, 4, size=steps),
        "rewards": rng.normal(size=steps),
        "render_qpos": rng.normal(size=(steps + 1, 2)),
        "render_seed": np.array(seed, dtype=np.int64),
    }


def must(value: T | None) -> T:
    """``value``, which the test expects to be there (a lease, a ranking, a feed entry)."""
    assert value is not None
    return value
