"""The queue as labellers see it, per (env, run); priorities and withdrawal by the trainer."""

from __future__ import annotations

import httpx
import pytest

from server.client import LeopardAPIError
from tests.server.helpers import must, new_env, trajectory
from tests.support.server_process import ServerProcess, table_counts


def _queries(server: ServerProcess, env: str, run: str, count: int) -> list[int]:
    trainer = server.client("trainer")
    stored = trainer.upload_trajectory(env, trajectory(40), run=run, iteration=0)
    return [
        trainer.create_query(env, (stored.id, i, 8), (stored.id, 30, 8)).id for i in range(count)
    ]


def test_stats_count_each_task_as_the_caller_sees_it(leopard_server: ServerProcess) -> None:
    env = new_env(leopard_server.client("trainer"))
    first = _queries(leopard_server, env, "run-a", 3)
    _queries(leopard_server, env, "run-b", 2)
    alice = leopard_server.client(leopard_server.token("labeller"))
    bob = leopard_server.client(leopard_server.token("labeller"))
    assert must(alice.lease_query(env, run="run-a")).query_id == first[0]
    bob.answer_query(must(bob.lease_query(env, run="run-a")).query_id, "a", 1.0)
    tasks = {(t.env, t.run): t for t in alice.queue_stats(env).tasks}
    assert set(tasks) == {(env, "run-a"), (env, "run-b")}
    run_a = tasks[(env, "run-a")]
    # run-a: one answered (closed), alice holds one, one free.
    assert (run_a.open, run_a.available, run_a.leased_by_others) == (2, 2, 0)
    mine_seen_by_bob = {(t.env, t.run): t for t in bob.queue_stats(env).tasks}[(env, "run-a")]
    assert (mine_seen_by_bob.available, mine_seen_by_bob.leased_by_others) == (1, 1)
    assert tasks[(env, "run-b")].open == 2
    assert (env, "run-a") in {(t.env, t.run) for t in alice.queue_stats().tasks}


def test_queries_take_their_run_from_the_trajectory_and_lease_by_run(
    leopard_server: ServerProcess,
) -> None:
    env = new_env(leopard_server.client("trainer"))
    _queries(leopard_server, env, "run-a", 1)
    (wanted,) = _queries(leopard_server, env, "run-b", 1)
    labeller = leopard_server.client(leopard_server.token("labeller"))
    lease = must(labeller.lease_query(env, run="run-b"))
    assert (lease.query_id, lease.run) == (wanted, "run-b")
    assert labeller.lease_query(env, run="run-c") is None
    listed = leopard_server.client("trainer").list_queries(env, run="run-b")
    assert [q.id for q in listed] == [wanted] and listed[0].run == "run-b"


def test_new_priorities_reorder_the_lease(leopard_server: ServerProcess) -> None:
    env = new_env(leopard_server.client("trainer"))
    queries = _queries(leopard_server, env, "r", 3)
    trainer = leopard_server.client("trainer")
    result = trainer.update_queries(priorities={queries[2]: 9.0, queries[0]: -1.0})
    assert result.reprioritised == sorted([queries[0], queries[2]]) and result.not_open == []
    labeller = leopard_server.client(leopard_server.token("labeller"))
    order = []
    while (lease := labeller.lease_query(env)) is not None:
        order.append(labeller.answer_query(lease.query_id, "a", 1.0).query_id)
    assert order == [queries[2], queries[1], queries[0]]


def test_withdrawn_queries_are_never_leased_and_their_holder_is_refused(
    leopard_server: ServerProcess,
) -> None:
    env = new_env(leopard_server.client("trainer"))
    held, free, answered = _queries(leopard_server, env, "r", 3)
    holder = leopard_server.client(leopard_server.token("labeller"))
    other = leopard_server.client(leopard_server.token("labeller"))
    trainer = leopard_server.client("trainer")
    trainer.update_queries(priorities={answered: 5.0, held: 4.0})
    other.answer_query(must(other.lease_query(env)).query_id, "a", 1.0)  # answers `answered`
    assert must(holder.lease_query(env)).query_id == held
    result = trainer.update_queries(withdraw=[held, free, answered])
    assert (result.withdrawn, result.not_open) == (sorted([held, free]), [answered])
    with pytest.raises(LeopardAPIError) as error:
        holder.answer_query(held, "b", 1.0)
    assert error.value.status_code == 409 and "withdrawn" in error.value.detail
    assert holder.lease_query(env) is None and other.lease_query(env) is None
    again = trainer.update_queries(withdraw=[held], priorities={free: 1.0})
    assert again.not_open == sorted([held, free]) and again.withdrawn == []
    assert trainer.get_query(held).withdrawn and not trainer.get_query(answered).withdrawn


def test_a_query_both_re_scored_and_withdrawn_is_refused_by_id_and_nothing_changes(
    leopard_server: ServerProcess,
) -> None:
    env = new_env(leopard_server.client("trainer"))
    both, other = _queries(leopard_server, env, "r", 2)
    trainer = leopard_server.client("trainer")
    before = table_counts(leopard_server.db_url)
    # The same id as a JSON float in one list and an integer in the other (schemathesis sent
    # that): one query, so the update is contradictory.
    body = {"priorities": [{"id": float(both), "priority": 3.0}], "withdraw": [other, both]}
    response = httpx.post(
        f"{leopard_server.url}/api/v1/queries/update",
        json=body,
        headers={"Authorization": f"Bearer {leopard_server.tokens['trainer']}"},
    )
    assert response.status_code == 422
    assert f"[{both}] are both re-scored and withdrawn" in response.json()["detail"]
    assert table_counts(leopard_server.db_url) == before
    assert [trainer.get_query(q).is_open for q in (both, other)] == [True, True]
    assert trainer.get_query(both).priority == 0.0


def test_a_bulk_update_naming_an_unknown_query_changes_nothing(
    leopard_server: ServerProcess,
) -> None:
    env = new_env(leopard_server.client("trainer"))
    (query_id,) = _queries(leopard_server, env, "r", 1)
    trainer = leopard_server.client("trainer")
    before = table_counts(leopard_server.db_url)
    with pytest.raises(LeopardAPIError) as error:
        trainer.update_queries(priorities={query_id: 7.0}, withdraw=[999_999])
    assert error.value.status_code == 404 and "999999" in error.value.detail
    assert table_counts(leopard_server.db_url) == before
    query = trainer.get_query(query_id)
    assert (query.priority, query.is_open) == (0.0, True)
    with pytest.raises(LeopardAPIError) as labeller_error:
        leopard_server.client("labeller").update_queries(withdraw=[query_id])
    assert labeller_error.value.status_code == 403
