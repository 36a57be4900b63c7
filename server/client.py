"""A small typed HTTP client for the feedback server; every other process talks through it.

Example::

    client = LeopardClient("http://127.0.0.1:8000", token)
    lease = client.lease_query(env="leopard/CliffWalking-v0")
    if lease is not None:
        client.answer_query(lease.query_id, "a", seconds=2.4)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, TypeVar
from urllib.parse import quote

import httpx
import numpy as np
from pydantic import BaseModel, TypeAdapter

from server.arrays import EnvArraySpec, decode_npz, encode_npz
from server.schemas import (
    AnswerPublic,
    Choice,
    DemonstrationPublic,
    EnvPublic,
    FeedbackPage,
    FragmentRef,
    Health,
    ImportResult,
    LabellerStatsPublic,
    Polarity,
    QueryLease,
    QueryPublic,
    RankingPublic,
    RunPublic,
    TrajectoryPublic,
    WhoAmI,
)

ModelT = TypeVar("ModelT", bound=BaseModel)
Fragment = FragmentRef | tuple[int, int, int] | Mapping[str, int]
API = "/api/v1"


class LeopardAPIError(Exception):
    """The server answered with an error status; ``detail`` says why."""

    def __init__(self, status_code: int, detail: str) -> None:
        super().__init__(f"{status_code}: {detail}")
        self.status_code = status_code
        self.detail = detail


class ServerUnavailable(ConnectionError):
    """The server could not be reached (refused, timed out, dropped)."""


def _fragment(value: Fragment) -> dict[str, int]:
    if isinstance(value, FragmentRef):
        return value.model_dump()
    if isinstance(value, tuple):
        trajectory_id, start, length = value
        return {"trajectory_id": trajectory_id, "start": start, "length": length}
    return dict(value)


def _env_path(env: str) -> str:
    return quote(env, safe="/")


class LeopardClient:
    """Calls the ``/api/v1`` routes with a bearer token and parses the replies.

    Args:
        base_url: e.g. ``http://127.0.0.1:8000``.
        token: as printed by ``leopard token create``.
        timeout: seconds per request.
    """

    def __init__(self, base_url: str, token: str, *, timeout: float = 10.0) -> None:
        self.base_url = base_url.rstrip("/")
        self._http = httpx.Client(
            base_url=self.base_url + API,
            headers={"Authorization": f"Bearer {token}"},
            timeout=timeout,
        )

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    def __enter__(self) -> LeopardClient:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    # -- plumbing ----------------------------------------------------------------------------

    def _request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        try:
            response = self._http.request(method, path, **kwargs)
        except httpx.TransportError as error:
            raise ServerUnavailable(f"{method} {self.base_url}{API}{path}: {error}") from error
        if response.status_code >= 400:
            try:
                detail = str(response.json().get("detail", response.text))
            except ValueError:
                detail = response.text or response.reason_phrase
            raise LeopardAPIError(response.status_code, detail)
        return response

    def _model(self, model: type[ModelT], method: str, path: str, **kwargs: Any) -> ModelT:
        return model.model_validate_json(self._request(method, path, **kwargs).content)

    def _models(self, model: type[ModelT], path: str, **kwargs: Any) -> list[ModelT]:
        content = self._request("GET", path, **kwargs).content
        return TypeAdapter(list[model]).validate_json(content)  # type: ignore[valid-type]

    # -- health and identity -----------------------------------------------------------------

    def health(self) -> Health:
        return self._model(Health, "GET", "/health")

    def whoami(self) -> WhoAmI:
        return self._model(WhoAmI, "GET", "/whoami")

    # -- environments ------------------------------------------------------------------------

    def create_env(
        self,
        name: str,
        spec: EnvArraySpec,
        *,
        fragment_length: int,
        gym_id: str | None = None,
        kwargs: Mapping[str, Any] | None = None,
    ) -> EnvPublic:
        """Register an env; registering the same definition again returns the existing one."""
        body = spec.model_dump() | {
            "name": name,
            "gym_id": gym_id or name,
            "kwargs": dict(kwargs or {}),
            "fragment_length": fragment_length,
        }
        return self._model(EnvPublic, "POST", "/envs", json=body)

    def get_env(self, name: str) -> EnvPublic:
        return self._model(EnvPublic, "GET", f"/envs/{_env_path(name)}")

    def list_envs(self) -> list[EnvPublic]:
        return self._models(EnvPublic, "/envs")

    # -- trajectories ------------------------------------------------------------------------

    def upload_trajectory(
        self,
        env: str,
        arrays: Mapping[str, np.ndarray] | bytes,
        *,
        run: str | None = None,
        iteration: int | None = None,
        policy_checkpoint: str | None = None,
        idempotency_key: str | None = None,
    ) -> TrajectoryPublic:
        """Upload an agent trajectory (arrays or npz bytes); a repeated key returns the first."""
        form = {"env": env, "run": run, "iteration": iteration}
        form |= {"policy_checkpoint": policy_checkpoint, "idempotency_key": idempotency_key}
        data = {key: str(value) for key, value in form.items() if value is not None}
        files = {"file": ("trajectory.npz", _npz_bytes(arrays), "application/octet-stream")}
        return self._model(TrajectoryPublic, "POST", "/trajectories", data=data, files=files)

    def get_trajectory(self, trajectory_id: int) -> TrajectoryPublic:
        return self._model(TrajectoryPublic, "GET", f"/trajectories/{trajectory_id}")

    def get_trajectory_arrays(self, trajectory_id: int) -> dict[str, np.ndarray]:
        return decode_npz(self._request("GET", f"/trajectories/{trajectory_id}/arrays").content)

    # -- queries -----------------------------------------------------------------------------

    def create_query(
        self,
        env: str,
        fragment_a: Fragment,
        fragment_b: Fragment,
        *,
        priority: float = 0.0,
        answers_wanted: int | None = None,
        idempotency_key: str | None = None,
    ) -> QueryPublic:
        """Ask labellers to compare two fragments (trajectory id, start, length)."""
        body = {
            "env": env,
            "fragment_a": _fragment(fragment_a),
            "fragment_b": _fragment(fragment_b),
            "priority": priority,
            "answers_wanted": answers_wanted,
            "idempotency_key": idempotency_key,
        }
        return self._model(QueryPublic, "POST", "/queries", json=body)

    def get_query(self, query_id: int) -> QueryPublic:
        return self._model(QueryPublic, "GET", f"/queries/{query_id}")

    def lease_query(
        self, env: str | None = None, *, seconds: float | None = None
    ) -> QueryLease | None:
        """Lease the next query this labeller has not answered; None when there is none."""
        response = self._request("POST", "/queries/lease", json={"env": env, "seconds": seconds})
        if response.status_code == 204:
            return None
        return QueryLease.model_validate_json(response.content)

    def answer_query(
        self, query_id: int, choice: Choice, seconds: float, *, lease_next: bool = False
    ) -> AnswerPublic:
        """Answer a leased query; with ``lease_next`` the reply's ``next`` is the next lease."""
        body = {"choice": choice, "seconds": seconds, "lease_next": lease_next}
        return self._model(AnswerPublic, "POST", f"/queries/{query_id}/answer", json=body)

    # -- demonstrations and rankings ---------------------------------------------------------

    def upload_demonstration(
        self,
        env: str,
        polarity: Polarity,
        arrays: Mapping[str, np.ndarray] | bytes,
        *,
        note: str = "",
    ) -> DemonstrationPublic:
        data = {"env": env, "polarity": polarity, "note": note}
        files = {"file": ("demonstration.npz", _npz_bytes(arrays), "application/octet-stream")}
        return self._model(DemonstrationPublic, "POST", "/demonstrations", data=data, files=files)

    def list_demonstrations(
        self, env: str, polarity: Polarity | None = None
    ) -> list[DemonstrationPublic]:
        params = {"env": env} | ({"polarity": polarity} if polarity else {})
        return self._models(DemonstrationPublic, "/demonstrations", params=params)

    def get_demonstration(self, demonstration_id: int) -> DemonstrationPublic:
        return self._model(DemonstrationPublic, "GET", f"/demonstrations/{demonstration_id}")

    def get_demonstration_arrays(self, demonstration_id: int) -> dict[str, np.ndarray]:
        path = f"/demonstrations/{demonstration_id}/arrays"
        return decode_npz(self._request("GET", path).content)

    def delete_demonstration(self, demonstration_id: int) -> None:
        """Delete a demonstration; it also leaves the current ranking of its polarity."""
        self._request("DELETE", f"/demonstrations/{demonstration_id}")

    def put_ranking(
        self, env: str, polarity: Polarity, tiers: Sequence[Sequence[int]]
    ) -> RankingPublic:
        body = {"tiers": [list(tier) for tier in tiers]}
        path = f"/envs/{_env_path(env)}/rankings/{polarity}"
        return self._model(RankingPublic, "PUT", path, json=body)

    def get_ranking(self, env: str, polarity: Polarity) -> RankingPublic | None:
        """The current ranking, or None if none was ever put."""
        response = self._request("GET", f"/envs/{_env_path(env)}/rankings/{polarity}")
        if response.status_code == 204:
            return None
        return RankingPublic.model_validate_json(response.content)

    # -- feedback, runs, statistics, archives ------------------------------------------------

    def feedback(self, env: str, *, after: int = 0, limit: int = 500) -> FeedbackPage:
        """Feedback newer than cursor ``after``, oldest first; pass ``next_cursor`` back."""
        params = {"env": env, "after": after, "limit": limit}
        return self._model(FeedbackPage, "GET", "/feedback", params=params)

    def put_run(
        self,
        name: str,
        *,
        env: str,
        phase: str,
        iteration: int = 0,
        progress: float = 0.0,
        metrics: Sequence[Mapping[str, Any]] = (),
        checkpoint: str | None = None,
    ) -> RunPublic:
        """Replace a run's state; ``metrics`` is its whole history, one record per entry."""
        body = {
            "env": env,
            "phase": phase,
            "iteration": iteration,
            "progress": progress,
            "metrics": [dict(record) for record in metrics],
            "checkpoint": checkpoint,
        }
        return self._model(RunPublic, "PUT", f"/runs/{quote(name, safe='')}", json=body)

    def get_run(self, name: str) -> RunPublic:
        return self._model(RunPublic, "GET", f"/runs/{quote(name, safe='')}")

    def list_runs(self, env: str | None = None) -> list[RunPublic]:
        return self._models(RunPublic, "/runs", params={"env": env} if env else {})

    def labeller_stats(self, env: str) -> LabellerStatsPublic:
        return self._model(LabellerStatsPublic, "GET", "/stats/labellers", params={"env": env})

    def export_env(self, env: str) -> bytes:
        """Everything one env holds, as one zip archive (JSON + npz)."""
        return self._request("GET", "/export", params={"env": env}).content

    def import_archive(self, data: bytes) -> ImportResult:
        files = {"file": ("export.zip", data, "application/zip")}
        return self._model(ImportResult, "POST", "/import", files=files)


def _npz_bytes(arrays: Mapping[str, np.ndarray] | bytes) -> bytes:
    return arrays if isinstance(arrays, bytes) else encode_npz(arrays)
