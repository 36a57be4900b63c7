"""The API's happy paths against a real server process (SQLite, and PostgreSQL by URL)."""

from __future__ import annotations

import time

import httpx
import numpy as np
import pytest

from server.client import LeopardAPIError
from tests.server.helpers import SPEC, must, new_env, trajectory
from tests.support.server_process import ServerProcess


def test_health_needs_no_token_and_whoami_names_the_token(leopard_server: ServerProcess) -> None:
    anonymous = leopard_server.client("not-a-token")
    assert anonymous.health().status == "ok"
    with pytest.raises(LeopardAPIError) as error:
        anonymous.whoami()
    assert error.value.status_code == 401
    me = leopard_server.client("labeller").whoami()
    assert (me.name, me.role) == ("test-labeller", "labeller")


def test_wrong_role_is_forbidden(leopard_server: ServerProcess) -> None:
    with pytest.raises(LeopardAPIError) as error:
        leopard_server.client("labeller").create_env("test/Nope-v0", SPEC, fragment_length=4)
    assert error.value.status_code == 403
    assert "trainer" in error.value.detail


def test_env_registration_is_idempotent_and_conflicts_on_change(
    leopard_server: ServerProcess,
) -> None:
    trainer = leopard_server.client("trainer")
    name = new_env(trainer)
    again = trainer.create_env(name, SPEC, fragment_length=8, gym_id="Toy-v0")
    assert again.id == trainer.get_env(name).id
    assert again.observation_space.shape == [3]
    assert name in [env.name for env in trainer.list_envs()]
    with pytest.raises(LeopardAPIError) as error:
        trainer.create_env(name, SPEC, fragment_length=4, gym_id="Toy-v0")
    assert error.value.status_code == 409


def test_trajectory_round_trip_and_idempotency_key(leopard_server: ServerProcess) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    arrays = trajectory(20)
    first = trainer.upload_trajectory(env, arrays, run="r", iteration=2, idempotency_key=env + "k")
    repeat = trainer.upload_trajectory(env, arrays, run="r", iteration=2, idempotency_key=env + "k")
    assert repeat.id == first.id and first.length == 20
    back = leopard_server.client("labeller").get_trajectory_arrays(first.id)
    assert back["actions"].dtype == np.int64
    np.testing.assert_array_equal(back["observations"], arrays["observations"])
    np.testing.assert_array_equal(back["render_qpos"], arrays["render_qpos"])
    assert int(back["render_seed"]) == 0
    other = trajectory(20, seed=1)
    with pytest.raises(LeopardAPIError) as error:
        trainer.upload_trajectory(env, other, run="r", iteration=2, idempotency_key=env + "k")
    assert error.value.status_code == 409


def test_same_arrays_are_stored_once(leopard_server: ServerProcess) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    first = trainer.upload_trajectory(env, trajectory(10, seed=5))
    second = trainer.upload_trajectory(env, trajectory(10, seed=5))
    assert first.id != second.id and first.sha256 == second.sha256


def _two_fragment_query(server: ServerProcess, env: str, priority: float = 0.0) -> int:
    trainer = server.client("trainer")
    stored = trainer.upload_trajectory(env, trajectory(20))
    query = trainer.create_query(env, (stored.id, 0, 8), (stored.id, 8, 8), priority=priority)
    return query.id


def test_lease_hands_out_highest_priority_first_and_once(leopard_server: ServerProcess) -> None:
    env = new_env(leopard_server.client("trainer"))
    low = _two_fragment_query(leopard_server, env, priority=0.0)
    high = _two_fragment_query(leopard_server, env, priority=5.0)
    alice = leopard_server.client(leopard_server.token("labeller"))
    bob = leopard_server.client(leopard_server.token("labeller"))
    lease_a = alice.lease_query(env)
    assert lease_a is not None and lease_a.query_id == high
    assert must(alice.lease_query(env)).query_id == high  # renewing returns the held lease
    lease_b = bob.lease_query(env)
    assert lease_b is not None and lease_b.query_id == low
    assert leopard_server.client(leopard_server.token("labeller")).lease_query(env) is None
    answer = alice.answer_query(high, "b", seconds=2.5)
    assert (answer.choice, answer.seconds) == ("b", 2.5)
    assert leopard_server.client("trainer").get_query(high).answers_count == 1


def test_expired_lease_returns_to_the_pool(leopard_server: ServerProcess) -> None:
    env = new_env(leopard_server.client("trainer"))
    query_id = _two_fragment_query(leopard_server, env)
    alice = leopard_server.client(leopard_server.token("labeller"))
    bob = leopard_server.client(leopard_server.token("labeller"))
    assert must(alice.lease_query(env, seconds=0.3)).query_id == query_id
    assert bob.lease_query(env) is None
    time.sleep(0.5)
    assert must(bob.lease_query(env)).query_id == query_id


def test_query_wanting_two_answers_goes_to_two_labellers(leopard_server: ServerProcess) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    stored = trainer.upload_trajectory(env, trajectory(20))
    query = trainer.create_query(env, (stored.id, 0, 8), (stored.id, 4, 8), answers_wanted=2)
    people = [leopard_server.client(leopard_server.token("labeller")) for _ in range(3)]
    assert [must(p.lease_query(env)).query_id for p in people[:2]] == [query.id, query.id]
    assert people[2].lease_query(env) is None
    people[0].answer_query(query.id, "a", 1.0)
    people[1].answer_query(query.id, "a", 3.0)
    assert trainer.get_query(query.id).answers_count == 2
    stats = trainer.labeller_stats(env)
    assert stats.agreement == 1.0
    assert sorted(must(s.median_seconds) for s in stats.labellers) == [1.0, 3.0]


def test_demonstrations_rankings_and_their_history(leopard_server: ServerProcess) -> None:
    env = new_env(leopard_server.client("trainer"))
    labeller = leopard_server.client("labeller")
    good, better = (
        labeller.upload_demonstration(env, "positive", trajectory(12, seed=i), note=f"n{i}")
        for i in range(2)
    )
    bad = labeller.upload_demonstration(env, "negative", trajectory(12, seed=2))
    assert [d.id for d in labeller.list_demonstrations(env, "positive")] == [good.id, better.id]
    assert labeller.get_ranking(env, "positive") is None
    first = labeller.put_ranking(env, "positive", [[better.id], [good.id]])
    assert must(labeller.get_ranking(env, "positive")).tiers == [[better.id], [good.id]]
    labeller.delete_demonstration(better.id)
    current = must(labeller.get_ranking(env, "positive"))
    assert current.id > first.id and current.tiers == [[good.id]]
    assert [d.id for d in labeller.list_demonstrations(env)] == [good.id, bad.id]
    with pytest.raises(LeopardAPIError) as error:
        labeller.get_demonstration_arrays(better.id)
    assert error.value.status_code == 404


def test_feedback_feed_pages_in_order_without_gaps(leopard_server: ServerProcess) -> None:
    env = new_env(leopard_server.client("trainer"))
    labeller = leopard_server.client("labeller")
    queries = [_two_fragment_query(leopard_server, env) for _ in range(5)]
    for _ in queries:
        lease = must(labeller.lease_query(env))
        labeller.answer_query(lease.query_id, "a", 1.0)
    demo = labeller.upload_demonstration(env, "negative", trajectory(5))
    labeller.put_ranking(env, "negative", [[demo.id]])
    trainer = leopard_server.client("trainer")
    seen, cursor = [], 0
    while True:
        page = trainer.feedback(env, after=cursor, limit=2)
        seen += page.items
        cursor = page.next_cursor
        if not page.has_more:
            break
    assert [item.kind for item in seen] == ["preference"] * 5 + ["demonstration", "ranking"]
    assert sorted(must(item.preference).query_id for item in seen[:5]) == sorted(queries)
    assert [item.cursor for item in seen] == sorted({item.cursor for item in seen})
    assert trainer.feedback(env, after=cursor).items == []


def test_run_status_is_replaced_by_put(leopard_server: ServerProcess) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    trainer.put_run("run-a", env=env, phase="rollout", metrics=[{"loss": 2.0}])
    trainer.put_run(
        "run-a",
        env=env,
        phase="agent",
        iteration=3,
        progress=0.5,
        metrics=[{"loss": 2.0}, {"loss": 1.0}],
        checkpoint="ckpt/3",
    )
    run = leopard_server.client("labeller").get_run("run-a")
    assert (run.phase, run.iteration, run.progress, run.checkpoint) == ("agent", 3, 0.5, "ckpt/3")
    assert [m["loss"] for m in run.metrics] == [2.0, 1.0]
    assert [r.name for r in trainer.list_runs(env)] == ["run-a"]


def test_answer_with_lease_next_hands_over_the_next_query(leopard_server: ServerProcess) -> None:
    env = new_env(leopard_server.client("trainer"))
    first = _two_fragment_query(leopard_server, env, priority=2.0)
    second = _two_fragment_query(leopard_server, env, priority=1.0)
    labeller = leopard_server.client(leopard_server.token("labeller"))
    assert must(labeller.lease_query(env)).query_id == first
    answer = labeller.answer_query(first, "equal", 0.7, lease_next=True)
    assert answer.next is not None and answer.next.query_id == second
    assert labeller.answer_query(second, "a", 0.7, lease_next=True).next is None


def test_openapi_documents_models_and_errors_for_every_route(
    leopard_server: ServerProcess,
) -> None:
    document = httpx.get(f"{leopard_server.url}/openapi.json").json()
    operations = [
        (path, method, operation)
        for path, methods in document["paths"].items()
        for method, operation in methods.items()
    ]
    assert len(operations) >= 20
    error_ref = "#/components/schemas/ErrorResponse"
    for path, method, operation in operations:
        responses = operation["responses"]
        success = [code for code in responses if code.startswith("2")]
        assert success, (method, path)
        if not path.endswith("/health"):
            for code in ("401", "422"):
                schema = responses[code]["content"]["application/json"]["schema"]
                assert schema == {"$ref": error_ref}, (method, path, code)
        content = responses[success[0]].get("content", {})
        if success[0] != "204":
            assert content, (method, path)
