"""The synthetic person: answers the server's queries from ground truth, over HTTP.

It makes only the calls the web UI makes: lease a query, fetch the two trajectories' arrays,
answer; upload demonstrations and put their rankings. Each fragment's return is the sum of its
ground-truth rewards (CliffWalking: the shaped reward, recomputed from cells and actions; every
other env: the recorded true rewards), and an `oracle.teacher.Teacher` turns the two returns
into an answer (the paper's Bernoulli(sigmoid(R_a - R_b)) by default).
"""

from __future__ import annotations

import hashlib
import logging
import threading
import time
from collections import Counter, OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from oracle.ground_truth import preference_rewards_for
from oracle.teacher import Choice, Teacher
from server.client import LeopardAPIError, LeopardClient, ServerUnavailable
from server.schemas import FragmentRef, QueryLease
from trainer.demos import DemoSet, find_demo_sets
from trainer.envs.ref import EnvRef, env_of
from trainer.types import Trajectory

logger = logging.getLogger("leopard.oracle")


@dataclass(frozen=True)
class OracleConfig:
    """How the oracle behaves.

    Attributes:
        env: answer only this env's queries (server env name); None answers every env.
        teacher: the noise model turning two returns into an answer.
        idle_seconds: wait between leases while no query is waiting.
        report_seconds: how often answers per minute are logged.
        cached_trajectories: trajectories whose arrays are kept (queries reuse them).
    """

    env: str | None = None
    teacher: Teacher = field(default_factory=Teacher)
    idle_seconds: float = 0.5
    report_seconds: float = 60.0
    cached_trajectories: int = 256

    def __post_init__(self) -> None:
        if self.idle_seconds <= 0 or self.report_seconds <= 0:
            raise ValueError("idle_seconds and report_seconds must be > 0")
        if self.cached_trajectories < 1:
            raise ValueError(f"cached_trajectories must be >= 1, got {self.cached_trajectories}")


class Oracle:
    """Plays the person through a `LeopardClient` (labeller token).

    Args:
        client: authenticated as a labeller.
        rng: draws the teacher's answers.
        config: behaviour (`OracleConfig`).
        clock: seconds, monotonic (tests may pass their own).
        sleep: how to wait while idle.
    """

    def __init__(
        self,
        client: LeopardClient,
        *,
        rng: np.random.Generator,
        config: OracleConfig = OracleConfig(),
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.client = client
        self.rng = rng
        self.config = config
        self.clock = clock
        self.sleep = sleep
        self.answers: Counter[str] = Counter()
        self._trajectories: OrderedDict[int, Trajectory] = OrderedDict()
        self._envs: dict[str, EnvRef] = {}

    # -- ground truth --------------------------------------------------------------------

    def _env(self, env: str) -> EnvRef:
        if env not in self._envs:
            public = self.client.get_env(env)
            self._envs[env] = env_of(public)
        return self._envs[env]

    def _trajectory(self, trajectory_id: int) -> Trajectory:
        if trajectory_id in self._trajectories:
            self._trajectories.move_to_end(trajectory_id)
        else:
            arrays = self.client.get_trajectory_arrays(trajectory_id)
            self._trajectories[trajectory_id] = Trajectory.from_arrays(arrays)
            if len(self._trajectories) > self.config.cached_trajectories:
                self._trajectories.popitem(last=False)
        return self._trajectories[trajectory_id]

    def fragment_return(self, env: str, fragment: FragmentRef) -> float:
        """Sum of the ground-truth rewards of transitions ``start .. start + length - 1``."""
        trajectory = self._trajectory(fragment.trajectory_id)
        rewards = preference_rewards_for(self._env(env))(trajectory)
        stop = fragment.start + fragment.length
        if stop > len(rewards):
            raise ValueError(
                f"fragment {fragment} runs past trajectory {fragment.trajectory_id}'s "
                f"{len(rewards)} steps"
            )
        return float(np.sum(rewards[fragment.start : stop]))

    # -- answering -----------------------------------------------------------------------

    def judge(self, lease: QueryLease) -> Choice:
        """The teacher's answer to a leased query."""
        try:
            return_a = self.fragment_return(lease.env, lease.fragment_a)
            return_b = self.fragment_return(lease.env, lease.fragment_b)
        except ValueError as error:  # e.g. no ground truth recorded: a person would skip it
            logger.warning("skipping query %d: %s", lease.query_id, error)
            return "skip"
        return self.config.teacher.choose(return_a, return_b, self.rng)

    def answer_one(self) -> Choice | None:
        """Lease one query and answer it; None when no query is waiting."""
        started = self.clock()
        lease = self.client.lease_query(self.config.env)
        if lease is None:
            return None
        choice = self.judge(lease)
        try:
            self.client.answer_query(lease.query_id, choice, seconds=self.clock() - started)
        except LeopardAPIError as error:  # e.g. the lease ran out meanwhile: try the next one
            logger.warning("answer to query %d refused: %s", lease.query_id, error.detail)
            return None
        self.answers[choice] += 1
        return choice

    def run(self, *, max_answers: int | None = None, stop: threading.Event | None = None) -> int:
        """Answer queries until ``max_answers`` are given (forever if None) or ``stop`` is set.

        Waits while no query is waiting or the server is unreachable; logs answers per minute.
        ``stop`` is checked between requests, so none is cut off halfway (KeyboardInterrupt
        also stops it); the answers so far stay given.

        Returns:
            The number of answers given by this call.
        """
        if max_answers is not None and max_answers < 0:
            raise ValueError(f"max_answers must be >= 0, got {max_answers}")
        given = 0
        window_start, window_answers = self.clock(), 0
        while (max_answers is None or given < max_answers) and not (stop and stop.is_set()):
            try:
                answered = self.answer_one() is not None
            except ServerUnavailable as error:
                logger.warning("server unavailable (%s); retrying", error)
                answered = False
            if answered:
                given += 1
                window_answers += 1
            else:
                self.sleep(self.config.idle_seconds)
            elapsed = self.clock() - window_start
            if elapsed >= self.config.report_seconds:
                rate = 60.0 * window_answers / elapsed
                logger.info("%.1f answers per minute; totals %s", rate, dict(self.answers))
                window_start, window_answers = self.clock(), 0
        return given

    # -- demonstrations ------------------------------------------------------------------

    def upload_demonstrations(self, demo_dir: str | Path) -> dict[tuple[str, str], list[int]]:
        """Upload every demonstration set under ``demo_dir`` and put its ranking.

        Sets are matched to server envs by gym id (all envs, or ``config.env`` only). A file
        already uploaded (same note, which carries its hash) is not uploaded again.

        Returns:
            The server ids of each (env, polarity) set, in file order.
        """
        uploaded: dict[tuple[str, str], list[int]] = {}
        envs = [e for e in self.client.list_envs() if self.config.env in (None, e.name)]
        for env in envs:
            self._envs[env.name] = env_of(env)
            for demo_set in find_demo_sets(demo_dir, self._envs[env.name]):
                uploaded[(env.name, demo_set.polarity)] = self._upload_set(env.name, demo_set)
        return uploaded

    def _upload_set(self, env: str, demo_set: DemoSet) -> list[int]:
        existing = {d.note: d.id for d in self.client.list_demonstrations(env, demo_set.polarity)}
        ids = []
        for path in demo_set.paths:
            data = path.read_bytes()
            note = (
                f"oracle {path.parent.name}/{path.name} sha256={hashlib.sha256(data).hexdigest()}"
            )
            if note not in existing:
                upload = self.client.upload_demonstration(env, demo_set.polarity, data, note=note)
                existing[note] = upload.id
            ids.append(existing[note])
        tiers = [[ids[i] for i in tier] for tier in demo_set.tiers]
        self.client.put_ranking(env, demo_set.polarity, tiers)
        logger.info("%s: %d %s demonstrations ranked", env, len(ids), demo_set.polarity)
        return ids
