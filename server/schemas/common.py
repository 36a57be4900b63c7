"""Names, text and id types shared by every part of the contract, and the small replies."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from server.arrays import NotBool

Role = Literal["labeller", "trainer", "admin"]
Polarity = Literal["positive", "negative"]
Choice = Literal["a", "b", "equal", "skip"]

# A name segment: safe characters, and not only dots (no "." or ".." path segments).
_SEGMENT = r"[A-Za-z0-9_.\-]*[A-Za-z0-9_\-][A-Za-z0-9_.\-]*"
# One optional namespace ("leopard/CliffWalking-v0"): at most one slash keeps
# /envs/{env}/rankings/{polarity} unambiguous.
ENV_NAME_REGEX = rf"{_SEGMENT}(?:/{_SEGMENT})?"
ENV_NAME_PATTERN = rf"^{ENV_NAME_REGEX}$"
NAME_PATTERN = r"^[A-Za-z0-9_.:@\-]*[A-Za-z0-9_:@\-][A-Za-z0-9_.:@\-]*$"
# People's names: printable, no control characters, not blank.
PERSON_PATTERN = r"^[^\x00-\x1f\x7f]*[^\x00-\x1f\x7f ][^\x00-\x1f\x7f]*$"
# INTEGER columns are 32-bit on PostgreSQL: bound every id and count so none overflows.
MAX_INT = 2**31 - 1
Id = Annotated[int, Field(ge=1, le=MAX_INT), NotBool]
Count = Annotated[int, Field(ge=0, le=MAX_INT), NotBool]
EnvName = Annotated[str, Field(pattern=ENV_NAME_PATTERN, max_length=200)]
RunName = Annotated[str, Field(pattern=NAME_PATTERN, max_length=200)]


def no_nul(value: str) -> str:
    """Refuse NUL: PostgreSQL text cannot hold it, so SQLite must not store it either."""
    if "\x00" in value:
        raise ValueError("must not contain NUL characters")
    return value


def one_line(value: str) -> str:
    if "\n" in value or "\r" in value:
        raise ValueError("must be one line (no line breaks)")
    return no_nul(value)


TEXT_SCHEMA: dict[str, Any] = {"pattern": r"^[^\x00]*$"}
LINE_SCHEMA: dict[str, Any] = {"pattern": r"^[^\x00\r\n]*$"}
Note = Annotated[
    str, AfterValidator(no_nul), Field(max_length=10_000, json_schema_extra=TEXT_SCHEMA)
]
Key = Annotated[
    str,
    AfterValidator(no_nul),
    Field(min_length=1, max_length=200, json_schema_extra=TEXT_SCHEMA),
]
Reference = Annotated[
    str, AfterValidator(no_nul), Field(max_length=4096, json_schema_extra=TEXT_SCHEMA)
]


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
    answers: int = Field(default=0, description="your answers on the server (not retracted)")
    answers_by_env: dict[str, int] = Field(default_factory=dict, description="the same, per env")


class FragmentRef(BaseModel):
    """Steps ``start`` .. ``start + length`` of a trajectory (observations start..start+length)."""

    model_config = ConfigDict(frozen=True)
    trajectory_id: Id
    start: Count
    length: Id
