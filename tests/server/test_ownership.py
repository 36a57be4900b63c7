"""Who may undo what: a labeller deletes only their own demonstrations; admins delete any;
a ranking records who saved it. (Answers: `test_answers.py`.)"""

from __future__ import annotations

import pytest

from server.client import LeopardAPIError
from tests.server.helpers import must, new_env, trajectory
from tests.support.server_process import ServerProcess, table_counts


def test_a_labeller_may_not_delete_another_labellers_demonstration(
    leopard_server: ServerProcess,
) -> None:
    env = new_env(leopard_server.client("trainer"))
    owner = leopard_server.client(leopard_server.token("labeller"))
    other = leopard_server.client(leopard_server.token("labeller"))
    demo = owner.upload_demonstration(env, "positive", trajectory(12))
    before = table_counts(leopard_server.db_url)
    with pytest.raises(LeopardAPIError) as error:
        other.delete_demonstration(demo.id)
    assert error.value.status_code == 403
    assert "uploader" in error.value.detail
    assert table_counts(leopard_server.db_url) == before
    assert [d.id for d in other.list_demonstrations(env)] == [demo.id]
    owner.delete_demonstration(demo.id)
    assert owner.list_demonstrations(env) == []


def test_an_admin_may_delete_anyones_demonstration(leopard_server: ServerProcess) -> None:
    env = new_env(leopard_server.client("trainer"))
    labeller = leopard_server.client(leopard_server.token("labeller"))
    demo = labeller.upload_demonstration(env, "negative", trajectory(12))
    leopard_server.client("admin").delete_demonstration(demo.id)
    assert labeller.list_demonstrations(env) == []


def test_a_ranking_records_who_saved_it(leopard_server: ServerProcess) -> None:
    env = new_env(leopard_server.client("trainer"))
    alice = leopard_server.client(leopard_server.token("labeller"))
    bob = leopard_server.client(leopard_server.token("labeller"))
    demos = [alice.upload_demonstration(env, "positive", trajectory(12, seed=i)) for i in range(2)]
    alice.put_ranking(env, "positive", [[demos[1].id], [demos[0].id]])
    assert must(bob.get_ranking(env, "positive")).author == alice.whoami().name
    bob.put_ranking(env, "positive", [[demos[0].id, demos[1].id]])
    assert must(alice.get_ranking(env, "positive")).author == bob.whoami().name
