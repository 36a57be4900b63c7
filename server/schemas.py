"""The API contract: request bodies (``XCreate``/``XUpdate``) and responses (``XPublic``).

Every other process imports these through `server.client`; the served OpenAPI document is
generated from them.
"""

from __future__ import annotations

import math
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from server.arrays import EnvArraySpec

Role = Literal["labeller", "trainer", "admin"]
Polarity = Literal["positive", "negative"]
Choice = Literal["a", "b", "equal", "skip"]
FeedbackKind = Literal["preference", "demonstration", "demonstration_deleted", "ranking"]

# One optional namespace ("leopard/CliffWalking-v0"): at most one slash keeps
# /envs/{env}/rankings/{polarity} unambiguous.
ENV_NAME_PATTERN = r"^[A-Za-z0-9_.\-]+(/[A-Za-z0-9_.\-]+)?$"
NAME_PATTERN = r"^[A-Za-z0-9_.:@\-]+$"
# INTEGER columns are 32-bit on PostgreSQL: bound every id and count so none overflows.
MAX_INT = 2**31 - 1
Id = Annotated[int, Field(ge=1, le=MAX_INT)]
Count = Annotated[int, Field(ge=0, le=MAX_INT)]


class ErrorResponse(BaseModel):
    """Every 4xx/5xx body: one sentence naming what was wrong."""

    detail: str


class Health(BaseModel):
    status: Literal["ok"] = "ok"
    version: str
    database: str = Field(description="backend name, e.g. sqlite or postgresql")


class WhoAmI(BaseModel):
    name: str
    role: Role


class EnvCreate(EnvArraySpec):
    """An environment registration: its array spec plus how to build it."""

    name: str = Field(pattern=ENV_NAME_PATTERN, max_length=200)
    gym_id: str = Field(min_length=1, max_length=200)
    kwargs: dict[str, Any] = Field(default_factory=dict, description="gymnasium.make kwargs")
    fragment_length: int = Field(ge=1, le=MAX_INT)

    @model_validator(mode="after")
    def _fragment_within_horizon(self) -> EnvCreate:
        if self.fragment_length > self.horizon:
            raise ValueError(
                f"fragment_length {self.fragment_length} exceeds the horizon {self.horizon}"
            )
        return self

    def array_spec(self) -> EnvArraySpec:
        """The part that validates uploads."""
        return EnvArraySpec(
            observation_space=self.observation_space,
            action_space=self.action_space,
            horizon=self.horizon,
            render_arrays=self.render_arrays,
        )


class EnvPublic(EnvCreate):
    id: int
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


class FragmentRef(BaseModel):
    """Steps ``start`` .. ``start + length`` of a trajectory (observations start..start+length)."""

    model_config = ConfigDict(frozen=True)
    trajectory_id: Id
    start: Count
    length: Id


class QueryCreate(BaseModel):
    env: str = Field(pattern=ENV_NAME_PATTERN, max_length=200)
    fragment_a: FragmentRef
    fragment_b: FragmentRef
    priority: float = Field(default=0.0, allow_inf_nan=False)
    answers_wanted: int | None = Field(
        default=None, ge=1, le=1000, description="default: the server's answers_per_query"
    )
    idempotency_key: str | None = Field(default=None, min_length=1, max_length=200)

    @model_validator(mode="after")
    def _distinct(self) -> QueryCreate:
        if self.fragment_a == self.fragment_b:
            raise ValueError("fragment_a and fragment_b are the same fragment")
        return self


class QueryPublic(BaseModel):
    id: int
    env: str
    fragment_a: FragmentRef
    fragment_b: FragmentRef
    priority: float
    answers_wanted: int
    answers_count: int
    created_at: datetime


class LeaseRequest(BaseModel):
    env: str | None = Field(default=None, pattern=ENV_NAME_PATTERN, max_length=200)
    seconds: float | None = Field(
        default=None, gt=0, allow_inf_nan=False, description="default: the server's lease time"
    )


class QueryLease(BaseModel):
    """A query handed to one labeller until ``expires_at``."""

    query_id: int
    env: str
    fragment_a: FragmentRef
    fragment_b: FragmentRef
    priority: float
    expires_at: datetime


class AnswerCreate(BaseModel):
    choice: Choice
    seconds: float = Field(ge=0, le=86_400, allow_inf_nan=False, description="time taken")
    lease_next: bool = Field(
        default=False, description="also lease your next query of the same env (as `next`)"
    )


class AnswerPublic(BaseModel):
    id: int
    query_id: int
    labeller: str
    choice: Choice
    seconds: float
    created_at: datetime
    next: QueryLease | None = Field(
        default=None, description="with lease_next: the next query leased to you, if any"
    )


class DemonstrationPublic(BaseModel):
    id: int
    env: str
    polarity: Polarity
    uploader: str
    note: str
    length: int
    sha256: str
    created_at: datetime


class RankingPut(BaseModel):
    """Tiers of demonstration ids, best first; ids in one tier are tied."""

    tiers: list[list[Id]] = Field(max_length=10_000)


class RankingPublic(BaseModel):
    id: int
    env: str
    polarity: Polarity
    tiers: list[list[int]]
    author: str
    created_at: datetime


class PreferencePublic(BaseModel):
    """An answer with the two fragments it compares."""

    answer_id: int
    query_id: int
    fragment_a: FragmentRef
    fragment_b: FragmentRef
    choice: Choice
    labeller: str
    seconds: float
    created_at: datetime


class FeedbackItem(BaseModel):
    """One feed entry; exactly the field named by ``kind`` is set."""

    cursor: int
    kind: FeedbackKind
    preference: PreferencePublic | None = None
    demonstration: DemonstrationPublic | None = None
    demonstration_id: int | None = Field(default=None, description="for demonstration_deleted")
    ranking: RankingPublic | None = None


class FeedbackPage(BaseModel):
    env: str
    items: list[FeedbackItem]
    next_cursor: int = Field(description="pass as `after` to get what comes next")
    has_more: bool


MetricValue = float | int | str | bool | None


class RunUpdate(BaseModel):
    """A run's whole state; PUT replaces it."""

    env: str = Field(pattern=ENV_NAME_PATTERN, max_length=200)
    phase: str = Field(min_length=1, max_length=64)
    iteration: int = Field(default=0, ge=0, le=MAX_INT)
    progress: float = Field(default=0.0, ge=0.0, le=1.0, allow_inf_nan=False)
    metrics: list[dict[str, MetricValue]] = Field(
        default_factory=list, description="metrics history, one record per step or iteration"
    )
    checkpoint: str | None = Field(default=None, max_length=4096)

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


class LabellerStats(BaseModel):
    labeller: str
    answers: int
    median_seconds: float | None
    shared_pairs: int = Field(description="answer pairs with another labeller on the same query")
    agreement: float | None = Field(description="fraction of shared pairs with the same choice")


class LabellerStatsPublic(BaseModel):
    env: str
    labellers: list[LabellerStats]
    agreement: float | None = Field(description="over all pairs of answers to shared queries")


class ImportResult(BaseModel):
    env: str
    counts: dict[str, int]
