"""A labeller's answer history: list, change and retract answers the trainer has not used."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from server import answers
from server.deps import DB, IdPath, Labelling, errors
from server.errors import Forbidden
from server.schemas import ENV_NAME_PATTERN, MAX_INT, AnswerChange, AnswerRecord
from server.schemas.common import PERSON_PATTERN

router = APIRouter(tags=["answers"])


@router.get("/answers", response_model=list[AnswerRecord], responses=errors(403, 404))
async def list_answers(
    db: DB,
    caller: Labelling,
    mine: bool = True,
    labeller: Annotated[
        str | None,
        Query(
            min_length=1,
            max_length=200,
            pattern=PERSON_PATTERN,
            description="admins: this person's",
        ),
    ] = None,
    env: Annotated[str | None, Query(pattern=ENV_NAME_PATTERN, max_length=200)] = None,
    before: Annotated[
        int | None, Query(ge=1, le=MAX_INT, description="answer ids below this (paging)")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 50,
) -> list[AnswerRecord]:
    """Your answers, newest first, with both fragments and whether each can still be undone.

    Admins may pass ``mine=false`` (everyone's) or ``labeller=NAME``.
    """
    if (not mine or labeller is not None) and not caller.is_admin:
        raise Forbidden("only admins may list other labellers' answers")
    who: int | None = caller.id
    if labeller is not None:
        who = await db.read(answers.labeller_id, name=labeller)
    elif not mine:
        who = None
    return await db.read(
        answers.list_answers, labeller_id=who, env_name=env, before=before, limit=limit
    )


@router.put(
    "/answers/{answer_id:int}",
    response_model=AnswerRecord,
    responses=errors(403, 404, 409, body=True),
)
async def change_answer(
    answer_id: IdPath, body: AnswerChange, db: DB, caller: Labelling
) -> AnswerRecord:
    """Change your answer's choice (409 once a trainer has trained on it)."""
    return await db.write(
        answers.change_answer, answer_id=answer_id, choice=body.choice, actor=caller
    )


@router.delete("/answers/{answer_id:int}", status_code=204, responses=errors(403, 404, 409))
async def retract_answer(answer_id: IdPath, db: DB, caller: Labelling) -> None:
    """Take your answer back (409 once a trainer has trained on it); the query reopens, and
    you may lease and answer it anew."""
    await db.write(answers.retract_answer, answer_id=answer_id, actor=caller)
