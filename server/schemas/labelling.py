"""Queries, leases, answers and the answer history."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated

from pydantic import BaseModel, Field, StrictBool, model_validator

from server.arrays import Float, NotBool
from server.schemas.common import Choice, Count, EnvName, FragmentRef, Id, Key, RunName

MAX_LEASE_SECONDS = 3600.0
MAX_BULK = 10_000


class QueryCreate(BaseModel):
    """A pair of fragments to compare. The two must differ (identical fragments are refused)."""

    env: EnvName
    fragment_a: FragmentRef
    fragment_b: FragmentRef
    priority: Float = Field(default=0.0, allow_inf_nan=False)
    answers_wanted: Annotated[int, Field(ge=1, le=1000), NotBool] | None = Field(
        default=None, description="default: the server's answers_per_query"
    )
    run: RunName | None = Field(
        default=None, description="the run asking; default: fragment_a's trajectory's run"
    )
    idempotency_key: Key | None = None

    @model_validator(mode="after")
    def _distinct(self) -> QueryCreate:
        if self.fragment_a == self.fragment_b:
            raise ValueError("fragment_a and fragment_b are the same fragment")
        return self


class QueryPublic(BaseModel):
    id: int
    env: str
    run: str | None
    fragment_a: FragmentRef
    fragment_b: FragmentRef
    priority: float
    answers_wanted: int
    answers_count: int
    is_open: bool = Field(description="wants more answers and is not withdrawn")
    withdrawn: bool
    created_at: datetime


class QueryPriority(BaseModel):
    id: Id
    priority: Float = Field(allow_inf_nan=False)


class QueryUpdate(BaseModel):
    """New priorities for open queries, and open queries to withdraw (never leased again).
    An id may not be both re-scored and withdrawn (422 naming it)."""

    priorities: list[QueryPriority] = Field(default_factory=list, max_length=MAX_BULK)
    withdraw: list[Id] = Field(
        default_factory=list,
        max_length=MAX_BULK,
        description="ids to withdraw; none of them may also be in priorities",
    )


class QueryUpdateResult(BaseModel):
    reprioritised: list[int] = Field(description="open queries whose priority was set")
    withdrawn: list[int] = Field(description="queries withdrawn by this call")
    not_open: list[int] = Field(
        description="ids left alone: already fully answered or withdrawn before this call"
    )


class TaskQueue(BaseModel):
    """The open queries of one (env, run), as the calling labeller sees them."""

    env: str
    run: str | None
    open: int = Field(description="open queries")
    available: int = Field(description="open queries you could lease now")
    leased_by_others: int = Field(description="open queries under another labeller's live lease")


class QueueStats(BaseModel):
    tasks: list[TaskQueue] = Field(description="every (env, run) with open queries")


class LeaseRequest(BaseModel):
    env: EnvName | None = None
    run: RunName | None = Field(default=None, description="lease only this run's queries")
    seconds: (
        Annotated[float, Field(gt=0, le=MAX_LEASE_SECONDS, allow_inf_nan=False), NotBool] | None
    ) = Field(default=None, description="default: the server's lease time")


class QueryLease(BaseModel):
    """A query handed to one labeller until ``expires_at``."""

    query_id: int
    env: str
    run: str | None = None
    fragment_a: FragmentRef
    fragment_b: FragmentRef
    priority: float
    expires_at: datetime


class AnswerCreate(BaseModel):
    choice: Choice
    seconds: Float = Field(ge=0, le=86_400, allow_inf_nan=False, description="time taken")
    lease_next: StrictBool = Field(
        default=False, description="also lease your next query of the same env (as `next`)"
    )
    next_run: RunName | None = Field(
        default=None, description="with lease_next: lease the next query of this run only"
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


class AnswerChange(BaseModel):
    choice: Choice


class Consumption(BaseModel):
    """Which trainer iteration trained on an answer first."""

    run: str
    iteration: int
    at: datetime


class AnswerRecord(BaseModel):
    """One answer in a labeller's history."""

    id: int
    query_id: int
    env: str
    run: str | None
    labeller: str
    fragment_a: FragmentRef
    fragment_b: FragmentRef
    choice: Choice
    seconds: float
    created_at: datetime
    updated_at: datetime | None = Field(description="when the choice was last changed")
    changeable: bool = Field(description="no trainer has consumed it: it may be undone")
    consumed: Consumption | None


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


class ConsumeRequest(BaseModel):
    """The answers a trainer iteration is about to train on."""

    env: EnvName
    run: RunName
    iteration: Count
    answer_ids: list[Id] = Field(max_length=100_000)


class ConsumedFeedback(BaseModel):
    """The current state of each consumed answer: train on exactly these."""

    env: str
    run: str
    iteration: int
    preferences: list[PreferencePublic] = Field(description="current choices, by answer id")
    retracted: list[int] = Field(description="asked-for answers that were retracted: left out")
