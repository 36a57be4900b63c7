"""The daemon's side of the feedback server: uploads, queries, the feed, waiting for people.

With a scored query selection (``disagreement``, ``entropy``) each query's priority is its
score, so labellers see the most informative pairs first; before an iteration's queries go
out, the run's open queries are re-scored with the newest reward model, and those it would no
longer ask (scored below this iteration's cut) are withdrawn before anyone answers them.
Otherwise newer iterations get higher priority, as before.

Every call goes through `call_with_retry`, so the server may restart at any moment; every
creating call carries an idempotency key from `trainer.daemon.keys`, so repeating it after a
crash or a lost reply never creates a second object.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from server.client import LeopardClient
from server.schemas import FragmentRef, QueryPublic
from trainer.daemon.config import WaitPolicy
from trainer.daemon.keys import idempotency_key
from trainer.daemon.ledger import RETRACTED, FeedbackLedger, StoredPreference
from trainer.daemon.retry import RetryPolicy, call_with_retry
from trainer.daemon.status import StatusReporter
from trainer.interrupt import StopRequested
from trainer.types import DemonstrationSet, Fragment, Polarity, Preference, Ranking, Trajectory

if TYPE_CHECKING:  # trainer.query_selection imports torch: not before the start-up checks
    from trainer.query_selection import Pair, QuerySelection

T = TypeVar("T")
FragmentOnServer = tuple[int, int, int]  # (trajectory id, start, length)
Progress = Callable[[float, str, int | None], None]
PairScorer = Callable[[Sequence[Trajectory], Sequence["Pair"]], Sequence[float]]

logger = logging.getLogger(__name__)

FEED_PAGE = 500


class ServerFeedback:
    """Talks to the server for one run of one env.

    Args:
        client: an authenticated client (trainer or admin token).
        env: the server's env name.
        run: the run's name; part of every idempotency key.
        retry: backoff while the server is away.
        rng: jitter of the backoff (kept apart from the training Generator so that retries do
            not change what a resumed run samples).
        stop: set when the daemon should stop; waits end early with `StopRequested`.
    """

    def __init__(
        self,
        client: LeopardClient,
        *,
        env: str,
        run: str,
        retry: RetryPolicy,
        rng: np.random.Generator,
        stop: threading.Event,
    ) -> None:
        self.client = client
        self.env = env
        self.run = run
        self.retry = retry
        self.rng = rng
        self.stop = stop

    def call(self, what: str, request: Callable[[], T]) -> T:
        """One request, retried with backoff while the server is unavailable."""
        return call_with_retry(request, policy=self.retry, rng=self.rng, stop=self.stop, what=what)

    def upload_trajectories(
        self,
        trajectories: Sequence[Trajectory],
        *,
        iteration: int,
        checkpoint: str | None = None,
        progress: Callable[[int, int], None] | None = None,
    ) -> list[int]:
        """Upload one iteration's rollouts; returns their server ids in order.
        ``progress(uploaded, total)`` follows each upload (a first phase may hold thousands)."""

        def upload(index: int, trajectory: Trajectory) -> int:
            public = self.client.upload_trajectory(
                self.env,
                trajectory.to_arrays(),
                run=self.run,
                iteration=iteration,
                policy_checkpoint=checkpoint,
                idempotency_key=idempotency_key(self.run, iteration, "trajectory", index),
            )
            return public.id

        ids = []
        for index, trajectory in enumerate(trajectories):
            ids.append(self.call("trajectory upload", functools.partial(upload, index, trajectory)))
            if progress is not None:
                progress(index + 1, len(trajectories))
        return ids

    def create_queries(
        self,
        pairs: Sequence[tuple[FragmentOnServer, FragmentOnServer]],
        *,
        iteration: int,
        priorities: Sequence[float] | None = None,
    ) -> list[int]:
        """Create one iteration's queries with the given priorities (default: the iteration
        number, so newer iterations come first)."""
        if priorities is not None and len(priorities) != len(pairs):
            raise ValueError(f"{len(priorities)} priorities for {len(pairs)} queries")

        def create(index: int, a: FragmentOnServer, b: FragmentOnServer) -> int:
            priority = float(iteration) if priorities is None else float(priorities[index])
            public = self.client.create_query(
                self.env,
                a,
                b,
                priority=priority,
                idempotency_key=idempotency_key(self.run, iteration, "query", index),
            )
            return public.id

        return [
            self.call("query creation", functools.partial(create, index, a, b))
            for index, (a, b) in enumerate(pairs)
        ]

    def open_queries(self) -> list[QueryPublic]:
        """Every open query of this run, oldest first."""
        found: list[QueryPublic] = []
        while True:
            after = found[-1].id if found else 0
            request = functools.partial(
                self.client.list_queries, self.env, run=self.run, after=after, limit=FEED_PAGE
            )
            page = self.call("query listing", request)
            found += page
            if len(page) < FEED_PAGE:
                return found

    def update_queries(self, priorities: dict[int, float], withdraw: Sequence[int]) -> None:
        """Re-score and withdraw open queries (repeating it changes nothing more)."""
        request = functools.partial(
            self.client.update_queries, priorities=priorities, withdraw=list(withdraw)
        )
        self.call("query update", request)

    def pull(self, ledger: FeedbackLedger) -> int:
        """Fold everything the feed holds beyond the ledger's cursor into it.

        Returns:
            How many answers (preferences, skips included) were new, less those taken back.
        """
        before = ledger.live_answers()
        while True:
            request = functools.partial(
                self.client.feedback, self.env, after=ledger.cursor, limit=FEED_PAGE
            )
            page = self.call("feedback feed", request)
            for item in page.items:
                ledger.apply(item, self._demonstration_arrays)
            # The feed may skip positions (other envs' items); its next cursor is past them.
            ledger.cursor = max(ledger.cursor, page.next_cursor)
            if not page.has_more:
                return ledger.live_answers() - before

    def consume(
        self, answers: Sequence[StoredPreference], *, iteration: int
    ) -> list[StoredPreference]:
        """Tell the server these answers are trained on now; returns their current versions.

        From here on the server refuses to change or retract them, so what the loop trains on
        is what the labeller sees in their history. Answers taken back meanwhile are left out.
        """
        if not answers:
            return []
        ids = [answer.answer_id for answer in answers]
        request = functools.partial(
            self.client.consume_feedback,
            self.env,
            run=self.run,
            iteration=iteration,
            answer_ids=ids,
        )
        consumed = self.call("feedback consumption", request)
        return [StoredPreference.from_public(p) for p in consumed.preferences]

    def _demonstration_arrays(self, demonstration_id: int) -> dict[str, np.ndarray]:
        return self.call(
            "demonstration download",
            lambda: self.client.get_demonstration_arrays(demonstration_id),
        )

    def wait_for_feedback(
        self,
        ledger: FeedbackLedger,
        *,
        policy: WaitPolicy,
        answers_before: int,
        since: float,
        progress: Progress,
        clock: Callable[[], float] = time.time,
    ) -> None:
        """Pull the feed every ``poll_seconds`` until the wait policy is satisfied.

        Args:
            ledger: updated in place as feedback arrives.
            policy: "answers" (at least K answers beyond ``answers_before``) or "schedule".
            answers_before: ledger answers already handed to the loop; the rest are new.
            since: wall-clock time the queries went out (for "schedule").
            progress: called with the fraction done, a line for the status and the answers
                still needed (None on a schedule).
            clock: wall clock in seconds.

        Raises:
            StopRequested: the daemon was asked to stop while waiting.
        """
        while True:
            self.pull(ledger)
            new = ledger.live_answers(answers_before)
            if policy.mode == "answers":
                wanted = policy.min_answers
                fraction = 1.0 if wanted == 0 else min(new / wanted, 1.0)
                progress(fraction, f"{new}/{wanted} answers", max(wanted - new, 0))
                if new >= wanted:
                    return
            else:
                waited = clock() - since
                fraction = 1.0 if policy.interval_seconds == 0 else waited / policy.interval_seconds
                progress(min(fraction, 1.0), f"{new} answers, {waited:.0f}s waited", None)
                if waited >= policy.interval_seconds:
                    return
            if self.stop.wait(policy.poll_seconds):
                raise StopRequested("stop requested while waiting for feedback")


class ServerFeedbackSource:
    """The loop's `FeedbackSource`, answered by people through the server.

    `preferences` turns the loop's fragment pairs into queries on the server, waits as the
    wait policy says, and returns every answer not handed to the loop before (late answers to
    earlier queries included); `demonstrations` returns the demonstrations and rankings as of
    the latest pull.

    Args:
        server: the server connection of this run.
        ledger: feedback pulled so far (restored from a checkpoint on resume).
        delivered: how many of the ledger's answers the loop already has.
        trajectory_ids: returns the server id of every trajectory of the loop's pool, in order.
        iteration: returns the loop's current iteration (for idempotency keys).
        wait: when to stop waiting for answers.
        status: where the waiting is reported.
        selection: returns the loop's latest `QuerySelection` (its scores become the
            queries' priorities); None, or a selection without scores: priority by iteration.
        scorer: re-scores pairs of fragments of the pool with the newest reward model, for
            withdrawing the open queries it would no longer ask.
    """

    def __init__(
        self,
        server: ServerFeedback,
        *,
        ledger: FeedbackLedger,
        delivered: int,
        trajectory_ids: Callable[[], Sequence[int]],
        iteration: Callable[[], int],
        wait: WaitPolicy,
        status: StatusReporter,
        selection: Callable[[], QuerySelection | None] = lambda: None,
        scorer: PairScorer | None = None,
    ) -> None:
        self.server = server
        self.ledger = ledger
        self.delivered = delivered
        self.trajectory_ids = trajectory_ids
        self.iteration = iteration
        self.wait = wait
        self.status = status
        self.selection = selection
        self.scorer = scorer
        self.withdrawn = 0  # queries withdrawn by this process, for the log
        self._pulled = False
        self._demo_ids: dict[Polarity, list[int]] = {"positive": [], "negative": []}

    def preferences(
        self, trajectories: Sequence[Trajectory], pairs: Sequence[tuple[Fragment, Fragment]]
    ) -> list[Preference]:
        """Create the queries, wait for people, return the answers the loop has not seen."""
        ids = list(self.trajectory_ids())
        if len(ids) != len(trajectories):
            raise RuntimeError(f"{len(ids)} server ids for a pool of {len(trajectories)}")
        iteration = self.iteration()
        self.status.phase("creating_queries", iteration=iteration)
        refs = [(_on_server(a, ids), _on_server(b, ids)) for a, b in pairs]
        selection = self.selection()
        scores = None if selection is None else selection.scores
        if scores is not None and selection is not None and selection.cut is not None:
            self._rescore_open(trajectories, ids, selection.cut)
        priorities = None if scores is None else [float(s) for s in scores]
        self.server.create_queries(refs, iteration=iteration, priorities=priorities)
        self.status.phase("waiting_for_feedback", iteration=iteration)
        self.server.wait_for_feedback(
            self.ledger,
            policy=self.wait,
            answers_before=self.delivered,
            since=time.time(),
            progress=lambda fraction, line, needed: self.status.progress(
                fraction, message=line, answers_needed=needed
            ),
        )
        self._pulled = True
        waiting = [p for p in self.ledger.preferences[self.delivered :] if p.choice != RETRACTED]
        fresh = self.server.consume(waiting, iteration=iteration)
        kept = {answer.answer_id for answer in fresh}
        for answer in waiting:
            if answer.answer_id not in kept:
                self.ledger.retract(answer.answer_id)
        for answer in fresh:
            self.ledger.record(answer)
        self.delivered = len(self.ledger.preferences)
        index_of = {trajectory_id: i for i, trajectory_id in enumerate(ids)}
        return [p for p in (_to_preference(a, index_of) for a in fresh) if p is not None]

    def _rescore_open(
        self, trajectories: Sequence[Trajectory], ids: Sequence[int], cut: float
    ) -> None:
        """Give the run's open queries the newest model's scores as priorities, and withdraw
        those scored below ``cut`` (the newest model would not ask them now)."""
        if self.scorer is None:
            return
        index_of = {trajectory_id: i for i, trajectory_id in enumerate(ids)}
        queries = [
            q
            for q in self.server.open_queries()
            if q.fragment_a.trajectory_id in index_of and q.fragment_b.trajectory_id in index_of
        ]
        if not queries:
            return
        pairs = [
            (_in_pool(q.fragment_a, index_of), _in_pool(q.fragment_b, index_of)) for q in queries
        ]
        scores = self.scorer(trajectories, pairs)
        keep = {q.id: float(s) for q, s in zip(queries, scores, strict=True) if s >= cut}
        withdraw = [q.id for q, s in zip(queries, scores, strict=True) if s < cut]
        self.server.update_queries(keep, withdraw)
        self.withdrawn += len(withdraw)
        logger.info(
            "re-scored %d open queries, withdrew %d the newest model no longer finds informative",
            len(keep),
            len(withdraw),
        )

    def demonstrations(self) -> DemonstrationSet:
        """Demonstrations and rankings as of the latest pull (pulling if none this round)."""
        if not self._pulled:
            self.server.pull(self.ledger)
        self._pulled = False
        sets: dict[Polarity, list[Trajectory]] = {}
        rankings: dict[Polarity, Ranking | None] = {}
        for polarity in ("positive", "negative"):
            ids = self.ledger.demonstration_ids(polarity)
            self._demo_ids[polarity] = ids
            sets[polarity] = [Trajectory.from_arrays(self.ledger.demonstrations[i][1]) for i in ids]
            position = {demo_id: p for p, demo_id in enumerate(ids)}
            tiers = tuple(tuple(position[i] for i in t) for t in self.ledger.ranking(polarity))
            rankings[polarity] = Ranking(tiers) if tiers else None
        return DemonstrationSet(
            positives=tuple(sets["positive"]),
            negatives=tuple(sets["negative"]),
            positive_ranking=rankings["positive"],
            negative_ranking=rankings["negative"],
        )

    def orderings(self) -> dict[str, Any]:
        """The orderings the loop trains on now, in server ids (written per iteration).

        Returns:
            ``preferences``: strict answers as ``{answer_id, query_id, better, worse}`` with
            fragments ``[trajectory_id, start, length]``; ``equal``, ``skipped``,
            ``foreign`` (fragments of trajectories outside this run's pool): answer ids;
            ``demonstrations``: ids per polarity; ``rankings``: tiers of ids per polarity.
        """
        own = set(self.trajectory_ids())
        summary: dict[str, Any] = {"preferences": [], "equal": [], "skipped": [], "foreign": []}
        for answer in self.ledger.preferences[: self.delivered]:
            if answer.choice == RETRACTED:
                continue
            if answer.fragment_a[0] not in own or answer.fragment_b[0] not in own:
                summary["foreign"].append(answer.answer_id)
            elif answer.choice in ("equal", "skip"):
                summary["equal" if answer.choice == "equal" else "skipped"].append(answer.answer_id)
            else:
                better, worse = answer.fragment_a, answer.fragment_b
                if answer.choice == "b":
                    better, worse = worse, better
                summary["preferences"].append(
                    {
                        "answer_id": answer.answer_id,
                        "query_id": answer.query_id,
                        "better": list(better),
                        "worse": list(worse),
                    }
                )
        summary["demonstrations"] = {p: list(ids) for p, ids in self._demo_ids.items()}
        alive = {p: set(ids) for p, ids in self._demo_ids.items()}
        summary["rankings"] = {
            p: [[i for i in tier if i in alive[p]] for tier in self.ledger.ranking(p)]
            for p in ("positive", "negative")
        }
        return summary


def _on_server(fragment: Fragment, ids: Sequence[int]) -> FragmentOnServer:
    return (ids[fragment.trajectory_index], fragment.start, fragment.length)


def _in_pool(fragment: FragmentRef, index_of: dict[int, int]) -> Fragment:
    return Fragment(index_of[fragment.trajectory_id], fragment.start, fragment.length)


def _to_preference(answer: StoredPreference, index_of: dict[int, int]) -> Preference | None:
    # Skips carry no order; answers about another run's trajectories are not about this pool.
    if answer.choice == "skip":
        return None
    a_id, a_start, a_length = answer.fragment_a
    b_id, b_start, b_length = answer.fragment_b
    if a_id not in index_of or b_id not in index_of:
        return None
    return Preference(
        Fragment(index_of[a_id], a_start, a_length),
        Fragment(index_of[b_id], b_start, b_length),
        answer.choice,  # type: ignore[arg-type]
    )
