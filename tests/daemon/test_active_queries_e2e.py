"""The trainer daemon with an ensemble and disagreement queries, against a real server.

Iteration 1 asks three pairs scored by the ensemble; the labeller answers two (the server
leases the highest priorities first), so one stays open. Before iteration 2's queries go out
the daemon re-scores it with the newest reward model: it is withdrawn, or it stays with its new
score, which then ranks among this iteration's.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from server.client import LeopardAPIError, LeopardClient
from server.schemas import QueryPublic
from tests.daemon.support import ENV, TINY, Daemons, trainer_command, wait_for
from tests.support.server_process import ServerProcess

pytestmark = pytest.mark.e2e

RUN = "active"


@pytest.fixture
def daemons() -> Iterator[Daemons]:
    started = Daemons()
    yield started
    started.kill_all()


def queries(client: LeopardClient, count: int) -> list[QueryPublic] | None:
    """The run's queries, oldest first, once there are ``count`` of them."""
    try:
        found = client.list_queries(ENV, run=RUN, open_only=False)
    except LeopardAPIError:  # the daemon has not registered the env yet
        return None
    return found if len(found) >= count else None


def answer(labeller: LeopardClient, count: int) -> list[int]:
    answered = []
    for _ in range(count):
        lease = labeller.lease_query(env=ENV, run=RUN)
        assert lease is not None
        labeller.answer_query(lease.query_id, "a", seconds=1.0)
        answered.append(lease.query_id)
    return answered


def test_scored_queries_are_asked_by_priority_and_stale_ones_are_rescored(
    server: ServerProcess, tmp_path: Path, daemons: Daemons
) -> None:
    labeller, trainer = server.client("labeller"), server.client("trainer")
    config = tmp_path / "ensemble.toml"
    config.write_text("[reward_model]\nensemble_size = 3\n")
    command = trainer_command(
        server.url,
        server.tokens["trainer"],
        tmp_path,
        *TINY,
        "--queries-per-iteration",
        "3",
        "--wait-min-answers",
        "2",
        "--query-selection",
        "disagreement",
        "--config",
        str(config),
        run=RUN,
    )
    daemon = daemons.start(command, tmp_path / "daemon.log")
    first = wait_for(lambda: queries(trainer, 3), timeout=120, what="iteration 1's queries")
    scores = {q.id: q.priority for q in first}
    # Scores are variances of probabilities, not the iteration number of unscored queries.
    assert all(0 < s <= 0.25 for s in scores.values()), scores
    by_score = sorted(scores, key=lambda i: -scores[i])
    assert sorted(answer(labeller, 2)) == sorted(by_score[:2])
    leftover = by_score[2]
    wait_for(lambda: queries(trainer, 6), timeout=120, what="iteration 2's queries")
    answer(labeller, 2)
    assert daemon.wait(timeout=180) == 0, daemon.output()

    final = {q.id: q for q in trainer.list_queries(ENV, run=RUN, open_only=False)}
    second = [q for i, q in final.items() if i not in scores]
    assert len(second) == 3
    stale = final[leftover]
    if not stale.withdrawn:
        assert stale.priority != scores[leftover]  # re-scored by the newest model
        assert stale.priority >= min(q.priority for q in second)
    assert "re-scored 1 open queries" in daemon.output() or "withdrew 1" in daemon.output()
    metrics = trainer.get_run(RUN).metrics
    disagreement = [m["query_disagreement"] for m in metrics if "query_disagreement" in m]
    assert len(disagreement) == 2
    assert all(isinstance(d, float) and d > 0 for d in disagreement)
