"""Environment registrations, agent trajectories and trainer runs."""

from __future__ import annotations

import math
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, Field, field_validator, model_validator

from server.arrays import EnvArraySpec, Float, Int, NotBool
from server.schemas.common import (
    LINE_SCHEMA,
    MAX_INT,
    TEXT_SCHEMA,
    EnvName,
    Reference,
    no_nul,
    one_line,
)

# "CartPole-v1", "ALE/Pong-v5", or gymnasium's "module:EnvId" form.
GYM_ID_PATTERN = r"^([A-Za-z_][A-Za-z0-9_.]*:)?[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)*$"
MODULE_PATTERN = r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$"
ENTRY_POINT_PATTERN = (
    r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_]\w*)*$"
)
RenderPath = Literal["render_state", "mujoco_state", "replay", "frames"]
Task = Annotated[str, AfterValidator(no_nul), Field(max_length=2000, json_schema_extra=TEXT_SCHEMA)]


class EnvCreate(EnvArraySpec):
    """An environment registration: its array spec plus how another process makes it.

    A process imports ``env_package`` (if set), registers ``entry_point`` (if set) under
    ``gym_id`` with ``gymnasium.register``, then calls ``gymnasium.make(gym_id, **kwargs)``.
    """

    name: EnvName
    gym_id: str | None = Field(
        default=None,
        pattern=GYM_ID_PATTERN,
        max_length=200,
        description="a gymnasium id, possibly 'module:EnvId'; default: the env's name",
    )
    entry_point: str | None = Field(
        default=None,
        pattern=ENTRY_POINT_PATTERN,
        max_length=300,
        description="'package.module:ClassName' to register under gym_id, if not registered",
    )
    env_package: str | None = Field(
        default=None,
        pattern=MODULE_PATTERN,
        max_length=200,
        description="a module to import before making the env, e.g. 'minigrid'",
    )
    kwargs: dict[str, Any] = Field(default_factory=dict, description="keyword arguments")
    fragment_length: Int = Field(ge=1, le=MAX_INT)
    task: Task = Field(default="", description="what 'better' means, shown above the clips")
    render_path: RenderPath = Field(
        default="render_state",
        description=(
            "how clips are re-rendered: render_state (the env's own render arrays), "
            "mujoco_state (qpos/qvel), replay (reset with the seed, replay the actions), "
            "frames (captured render_frames)"
        ),
    )

    @model_validator(mode="after")
    def _complete(self) -> EnvCreate:
        if self.fragment_length > self.horizon:
            raise ValueError(
                f"fragment_length {self.fragment_length} exceeds the horizon {self.horizon}"
            )
        if self.gym_id is None:
            self.gym_id = self.name
        return self

    def array_spec(self) -> EnvArraySpec:
        """The part that validates uploads."""
        return EnvArraySpec(
            observation_space=self.observation_space,
            action_space=self.action_space,
            horizon=self.horizon,
            render_arrays=self.render_arrays,
        )


class EnvUpdate(BaseModel):
    """What may change after registration (trainer or admin)."""

    task: Task


class EnvPublic(EnvCreate):
    id: int
    gym_id: str  # always filled in on registration
    created_at: datetime


class TrajectoryPublic(BaseModel):
    id: int
    env: str
    run: str | None
    iteration: int | None
    policy_checkpoint: str | None
    length: int = Field(description="number of transitions T")
    sha256: str
    size_bytes: int
    created_at: datetime


MetricValue = float | int | str | bool | None


class RunUpdate(BaseModel):
    """A run's whole state; PUT replaces it."""

    env: EnvName
    phase: Annotated[
        str,
        AfterValidator(no_nul),
        Field(min_length=1, max_length=64, json_schema_extra=TEXT_SCHEMA),
    ]
    iteration: Int = Field(default=0, ge=0, le=MAX_INT)
    progress: Float = Field(default=0.0, ge=0.0, le=1.0, allow_inf_nan=False)
    metrics: list[dict[str, MetricValue]] = Field(
        default_factory=list,
        max_length=100_000,
        description="metrics history, one record per step or iteration",
    )
    checkpoint: Reference | None = None
    message: (
        Annotated[
            str, AfterValidator(one_line), Field(max_length=500, json_schema_extra=LINE_SCHEMA)
        ]
        | None
    ) = Field(default=None, description="one human line: what the trainer is doing or awaits")
    answers_needed: Annotated[int, Field(ge=0, le=MAX_INT), NotBool] | None = Field(
        default=None, description="answers still needed before the next iteration"
    )

    @field_validator("metrics")
    @classmethod
    def _finite(cls, value: list[dict[str, MetricValue]]) -> list[dict[str, MetricValue]]:
        for index, record in enumerate(value):
            for key, item in record.items():
                if isinstance(item, float) and not math.isfinite(item):
                    raise ValueError(f"metrics[{index}].{key} is not finite")
        return value


class RunPublic(RunUpdate):
    name: str
    created_at: datetime
    updated_at: datetime
