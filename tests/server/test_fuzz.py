"""Fuzz every operation of the served OpenAPI document (schemathesis): never a 5xx."""

from __future__ import annotations

import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error

from tests.server.helpers import new_env, trajectory
from tests.support.server_process import ServerProcess

EXAMPLES_PER_OPERATION = 15  # about 25 operations: a few hundred requests in all


def test_no_operation_answers_with_a_server_error(leopard_server: ServerProcess) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    stored = trainer.upload_trajectory(env, trajectory(20))
    trainer.create_query(env, (stored.id, 0, 8), (stored.id, 8, 8))
    schema = schemathesis.openapi.from_url(f"{leopard_server.url}/openapi.json")
    headers = {"Authorization": f"Bearer {leopard_server.tokens['admin']}"}
    operations = [result.ok() for result in schema.get_all_operations()]  # type: ignore[union-attr]
    assert len(operations) >= 20

    for operation in operations:

        @given(case=operation.as_strategy())
        @settings(
            max_examples=EXAMPLES_PER_OPERATION,
            deadline=None,
            suppress_health_check=list(HealthCheck),
            database=None,
        )
        def call(case: schemathesis.Case) -> None:
            case.call_and_validate(
                base_url=leopard_server.url, headers=headers, checks=[not_a_server_error]
            )

        call()
