"""Environments and their demonstration rankings.

Env names may hold one slash (``leopard/CliffWalking-v0``), so routes take them as a path
parameter that spans it: ``/envs/leopard/CliffWalking-v0/rankings/positive``.
"""

from __future__ import annotations

from fastapi import APIRouter, Response

from server import convert, crud
from server.deps import DB, AnyCaller, Labelling, ReadSession, Training, errors
from server.schemas import EnvCreate, EnvPublic, Polarity, RankingPublic, RankingPut

router = APIRouter(tags=["envs"])


@router.post("/envs", response_model=EnvPublic, status_code=201, responses=errors(403, 409))
async def create_env(body: EnvCreate, db: DB, _caller: Training, response: Response) -> EnvPublic:
    """Register an env (201); the identical definition again returns it with 200."""
    with db.transaction() as session:
        env, created = crud.create_env(session=session, env=body)
    response.status_code = 201 if created else 200
    return env


@router.get("/envs", response_model=list[EnvPublic], responses=errors())
async def list_envs(session: ReadSession, _caller: AnyCaller) -> list[EnvPublic]:
    return crud.list_envs(session=session)


@router.put(
    "/envs/{env:path}/rankings/{polarity}",
    response_model=RankingPublic,
    responses=errors(403, 404),
)
async def put_ranking(
    env: str, polarity: Polarity, body: RankingPut, db: DB, caller: Labelling
) -> RankingPublic:
    """Replace the current ranking (tiers best first); the old one stays in the history."""
    with db.transaction() as session:
        return crud.put_ranking(
            session=session, env_name=env, polarity=polarity, tiers=body.tiers, author_id=caller.id
        )


@router.get(
    "/envs/{env:path}/rankings/{polarity}",
    response_model=RankingPublic,
    responses=errors(404) | {204: {"description": "no ranking yet"}},
)
async def get_ranking(
    env: str, polarity: Polarity, session: ReadSession, _caller: AnyCaller
) -> RankingPublic | Response:
    """The current ranking, or 204 when none was ever put."""
    ranking = crud.get_ranking(session=session, env_name=env, polarity=polarity)
    return Response(status_code=204) if ranking is None else ranking


@router.get("/envs/{env:path}", response_model=EnvPublic, responses=errors(404))
async def get_env(env: str, session: ReadSession, _caller: AnyCaller) -> EnvPublic:
    return convert.env(crud.get_env_row(session=session, name=env))
