"""The daemon's server side against a real server: idempotent uploads, the feed, waiting."""

from __future__ import annotations

import threading
from collections.abc import Sequence

import numpy as np
import pytest

from server.client import LeopardAPIError, LeopardClient
from server.schemas import Choice
from tests.support.server_process import ServerProcess
from trainer.daemon.config import WaitPolicy
from trainer.daemon.ledger import FeedbackLedger, StoredPreference
from trainer.daemon.retry import RetryPolicy, StopRequested
from trainer.daemon.server_source import ServerFeedback, ServerFeedbackSource
from trainer.daemon.status import RunStatus, StatusReporter
from trainer.envs import array_spec
from trainer.envs.ref import EnvRef
from trainer.query_selection import Pair, QuerySelection
from trainer.types import Fragment, Trajectory

ENV = "leopard/CliffWalking-v0"


def connection(
    server: ServerProcess, run: str, stop: threading.Event | None = None
) -> ServerFeedback:
    """A connection for ``run`` to an env of its own (``test/<run>``), so that tests sharing
    the server never see each other's queries."""
    env = f"test/{run}"
    server.client("trainer").create_env(env, array_spec(EnvRef(ENV)), fragment_length=4, gym_id=ENV)
    return ServerFeedback(
        server.client("trainer"),
        env=env,
        run=run,
        retry=RetryPolicy(initial=0.05, maximum=0.1),
        rng=np.random.default_rng(0),
        stop=stop or threading.Event(),
    )


def walk(seed: int, steps: int = 10) -> Trajectory:
    rng = np.random.default_rng(seed)
    actions = rng.integers(0, 4, steps)
    return Trajectory(np.full(steps + 1, 36), actions, np.full(steps, -1.0))


def answer_all(labeller: LeopardClient, env: str, choices: dict[tuple[int, int], Choice]) -> None:
    """Answer every open query, choosing by its fragment a's (trajectory id, start)."""
    while (lease := labeller.lease_query(env=env)) is not None:
        a = lease.fragment_a
        labeller.answer_query(lease.query_id, choices[(a.trajectory_id, a.start)], seconds=0.5)


def test_repeated_uploads_and_queries_return_the_stored_ones(module_server: ServerProcess) -> None:
    source = connection(module_server, "dedup")
    trajectories = [walk(0), walk(1)]
    ids = source.upload_trajectories(trajectories, iteration=0)
    uploaded: list[tuple[int, int]] = []
    again = source.upload_trajectories(
        trajectories, iteration=0, progress=lambda *count: uploaded.append(count)
    )
    assert again == ids and uploaded == [(1, 2), (2, 2)]
    pairs = [((ids[0], 0, 4), (ids[1], 2, 4)), ((ids[1], 0, 4), (ids[0], 5, 4))]
    queries = source.create_queries(pairs, iteration=1)
    assert source.create_queries(pairs, iteration=1) == queries
    assert len(set(ids)) == 2 and len(set(queries)) == 2


def test_the_source_waits_for_answers_and_maps_them_onto_the_pool(
    module_server: ServerProcess,
) -> None:
    labeller = module_server.token("labeller")
    watchdog = threading.Event()  # ends the wait if the labelling thread dies
    connection_ = connection(module_server, "source", watchdog)
    pool = [walk(2), walk(3), walk(4)]
    ids = connection_.upload_trajectories(pool, iteration=0)
    published: list[RunStatus] = []
    source = ServerFeedbackSource(
        connection_,
        ledger=FeedbackLedger(),
        delivered=0,
        trajectory_ids=lambda: ids,
        iteration=lambda: 1,
        wait=WaitPolicy(min_answers=3, poll_seconds=0.05),
        status=StatusReporter(published.append, show_bar=False, min_interval=0),
    )
    pairs = [
        (Fragment(0, 0, 4), Fragment(1, 0, 4)),
        (Fragment(1, 3, 4), Fragment(2, 1, 4)),
        (Fragment(2, 0, 4), Fragment(0, 6, 4)),
    ]
    choices: dict[tuple[int, int], Choice] = {(ids[0], 0): "b", (ids[1], 3): "skip"}
    choices[(ids[2], 0)] = "equal"
    labelling = threading.Timer(
        0.3, answer_all, (module_server.client(labeller), connection_.env, choices)
    )
    labelling.start()
    threading.Timer(60, watchdog.set).start()
    preferences = source.preferences(pool, pairs)
    watchdog.set()
    labelling.join()
    # The skip carries no order; the others keep their fragments and choices.
    assert [(p.a, p.b, p.choice) for p in preferences] == [
        (pairs[0][0], pairs[0][1], "b"),
        (pairs[2][0], pairs[2][1], "equal"),
    ]
    phases = [s.phase for s in published]
    assert phases[:2] == ["creating_queries", "waiting_for_feedback"]
    assert published[-1].progress == 1.0
    needed = [s.answers_needed for s in published if s.answers_needed is not None]
    assert needed[0] == 3 and needed[-1] == 0
    assert needed == sorted(needed, reverse=True)
    assert source.delivered == 3


def test_waiting_ends_on_stop(module_server: ServerProcess) -> None:
    stop = threading.Event()
    connection_ = connection(module_server, "stop", stop)
    threading.Timer(0.2, stop.set).start()
    with pytest.raises(StopRequested):
        connection_.wait_for_feedback(
            FeedbackLedger(),
            policy=WaitPolicy(min_answers=10_000, poll_seconds=0.05),
            answers_before=0,
            since=0.0,
            progress=lambda fraction, line, needed: None,
        )


def test_the_schedule_proceeds_without_answers(module_server: ServerProcess) -> None:
    ticks = iter(range(100))
    seen: list[str] = []
    connection(module_server, "schedule").wait_for_feedback(
        FeedbackLedger(cursor=10**9),  # nothing new past here
        policy=WaitPolicy(mode="schedule", interval_seconds=3, poll_seconds=0.01),
        answers_before=0,
        since=0.0,
        progress=lambda fraction, line, needed: seen.append(line),
        clock=lambda: float(next(ticks)),
    )
    assert seen == [
        "0 answers, 0s waited",
        "0 answers, 1s waited",
        "0 answers, 2s waited",
        "0 answers, 3s waited",
    ]


def test_demonstrations_and_rankings_come_from_the_feed(module_server: ServerProcess) -> None:
    labeller = module_server.client(module_server.token("labeller"))
    connection_ = connection(module_server, "demos")
    env = connection_.env
    demo = {"observations": np.array([36, 24, 25]), "actions": np.array([0, 1])}
    first = labeller.upload_demonstration(env, "positive", demo)
    second = labeller.upload_demonstration(env, "positive", {**demo, "actions": np.array([0, 0])})
    labeller.put_ranking(env, "positive", [[second.id], [first.id]])
    source = ServerFeedbackSource(
        connection_,
        ledger=FeedbackLedger(),
        delivered=0,
        trajectory_ids=lambda: [],
        iteration=lambda: 1,
        wait=WaitPolicy(),
        status=StatusReporter(lambda status: None, show_bar=False),
    )
    demos = source.demonstrations()
    assert source.orderings()["demonstrations"] == {
        "positive": [first.id, second.id],
        "negative": [],
    }
    assert demos.positive_ranking is not None
    assert demos.positive_ranking.tiers == ((1,), (0,))  # positions in demos.positives
    np.testing.assert_array_equal(demos.positives[1].actions, [0, 0])
    assert demos.negatives == () and demos.negative_ranking is None


def test_answers_outside_the_pool_are_listed_but_not_trained_on() -> None:
    ledger = FeedbackLedger(
        cursor=4,
        preferences=[
            StoredPreference(1, 1, (10, 0, 4), (11, 2, 4), "b"),
            StoredPreference(2, 2, (10, 0, 4), (99, 0, 4), "a"),  # 99: another run's rollout
            StoredPreference(3, 3, (11, 0, 4), (10, 1, 4), "skip"),
        ],
    )
    offline = ServerFeedback(
        LeopardClient("http://127.0.0.1:9", "unused"),  # never called here
        env=ENV,
        run="offline",
        retry=RetryPolicy(),
        rng=np.random.default_rng(0),
        stop=threading.Event(),
    )
    source = ServerFeedbackSource(
        offline,
        ledger=ledger,
        delivered=3,
        trajectory_ids=lambda: [10, 11],
        iteration=lambda: 1,
        wait=WaitPolicy(),
        status=StatusReporter(lambda status: None, show_bar=False),
    )
    summary = source.orderings()
    assert summary["preferences"] == [
        {"answer_id": 1, "query_id": 1, "better": [11, 2, 4], "worse": [10, 0, 4]}
    ]
    assert (summary["foreign"], summary["skipped"], summary["equal"]) == ([2], [3], [])


def test_scored_queries_carry_their_scores_and_stale_ones_are_withdrawn(
    module_server: ServerProcess,
) -> None:
    """Iteration 1 asks two pairs scored 0.9 and 0.2; by iteration 2 the newest model scores
    them 0.7 and 0.3, and this iteration's cut is 0.5: the first stays open with its new
    priority, the second is withdrawn before anyone answers it."""
    connection_ = connection(module_server, "scored")
    pool = [walk(5), walk(6), walk(7)]
    ids = connection_.upload_trajectories(pool, iteration=0)
    iteration = 1
    latest: list[QuerySelection] = []
    newest_scores = {0: 0.7, 1: 0.3, 2: 0.8, 3: 0.6}  # by fragment a's start

    def rescore(trajectories: Sequence[Trajectory], pairs: Sequence[Pair]) -> list[float]:
        assert len(trajectories) == len(pool)
        return [newest_scores[a.start] for a, _ in pairs]

    source = ServerFeedbackSource(
        connection_,
        ledger=FeedbackLedger(),
        delivered=0,
        trajectory_ids=lambda: ids,
        iteration=lambda: iteration,
        wait=WaitPolicy(mode="schedule", interval_seconds=0, poll_seconds=0.05),
        status=StatusReporter(lambda status: None, show_bar=False),
        selection=lambda: latest[-1],
        scorer=rescore,
    )

    def ask(pairs: list[Pair], scores: list[float]) -> None:
        latest.append(
            QuerySelection("disagreement", pairs, scores=np.array(scores), cut=min(scores))
        )
        assert source.preferences(pool, pairs) == []  # nobody answers

    first = [(Fragment(0, 0, 4), Fragment(1, 0, 4)), (Fragment(1, 1, 4), Fragment(2, 0, 4))]
    ask(first, [0.9, 0.2])
    client = connection_.client
    opened = client.list_queries(connection_.env, run="scored")
    assert [q.priority for q in opened] == [0.9, 0.2]
    iteration = 2
    ask(
        [(Fragment(2, 2, 4), Fragment(0, 5, 4)), (Fragment(0, 3, 4), Fragment(2, 5, 4))], [0.8, 0.5]
    )
    still_open = {q.id: q.priority for q in client.list_queries(connection_.env, run="scored")}
    assert opened[1].id not in still_open and source.withdrawn == 1
    assert still_open[opened[0].id] == 0.7
    assert sorted(still_open.values(), reverse=True) == [0.8, 0.7, 0.5]
    labeller = module_server.client(module_server.token("labeller"))
    lease = labeller.lease_query(env=connection_.env)
    assert lease is not None and lease.fragment_a.start == 2  # the highest score first


def test_the_loop_trains_on_answers_as_changed_and_they_are_fixed_from_then_on(
    module_server: ServerProcess,
) -> None:
    labeller = module_server.client(module_server.token("labeller"))
    connection_ = connection(module_server, "changed")
    pool = [walk(5), walk(6), walk(7)]
    ids = connection_.upload_trajectories(pool, iteration=0)
    pairs = [(Fragment(0, 0, 4), Fragment(1, 0, 4)), (Fragment(1, 2, 4), Fragment(2, 2, 4))]
    pairs.append((Fragment(2, 0, 4), Fragment(0, 5, 4)))
    refs = [
        ((ids[a.trajectory_index], a.start, 4), (ids[b.trajectory_index], b.start, 4))
        for a, b in pairs
    ]
    connection_.create_queries(refs, iteration=1)
    answers = []
    for _ in pairs:
        lease = labeller.lease_query(env=connection_.env)
        assert lease is not None
        answers.append(labeller.answer_query(lease.query_id, "a", seconds=0.5))
    by_fragment = {labeller.get_query(a.query_id).fragment_a.trajectory_id: a for a in answers}
    changed, retracted = by_fragment[ids[0]], by_fragment[ids[1]]
    labeller.change_answer(changed.id, "b")
    labeller.retract_answer(retracted.id)
    source = ServerFeedbackSource(
        connection_,
        ledger=FeedbackLedger(),
        delivered=0,
        trajectory_ids=lambda: ids,
        iteration=lambda: 1,
        wait=WaitPolicy(min_answers=2, poll_seconds=0.05),
        status=StatusReporter(lambda status: None, show_bar=False, min_interval=0),
    )
    preferences = source.preferences(pool, pairs)  # same queries: idempotent, no new ones
    # The change is trained on, the retracted answer is not; the third stays as given.
    assert {(p.a, p.b, p.choice) for p in preferences} == {
        (pairs[0][0], pairs[0][1], "b"),
        (pairs[2][0], pairs[2][1], "a"),
    }
    assert source.ledger.counts()["answers"] == 2
    # What the loop has is now fixed: the labeller can no longer change or take it back.
    for attempt in (
        lambda: labeller.change_answer(changed.id, "a"),
        lambda: labeller.retract_answer(changed.id),
    ):
        with pytest.raises(LeopardAPIError) as refused:
            attempt()
        assert refused.value.status_code == 409
