"""schemathesis, every check and every phase (coverage, fuzzing, stateful), on every operation of
the served OpenAPI document: no failure at all (not only no 5xx).

`schemathesis.toml` beside this file lists the operations whose bodies carry rules a JSON Schema
cannot state (so a schema-valid body may get a 422), and why. A failure's report starts with the
seed st ran under; ``LEOPARD_TEST_SEED=<seed>`` runs it again with that seed.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from tests.server.helpers import new_env, trajectory
from tests.support.server_process import ServerProcess

CONFIG = Path(__file__).with_name("schemathesis.toml")
EXAMPLES_PER_OPERATION = 8  # with the coverage phase's own cases: about 2,000 requests in all


def test_every_operation_passes_every_schemathesis_check(
    leopard_server: ServerProcess, tmp_path: Path
) -> None:
    trainer = leopard_server.client("trainer")
    env = new_env(trainer)
    stored = trainer.upload_trajectory(env, trajectory(20))
    trainer.create_query(env, (stored.id, 0, 8), (stored.id, 8, 8))
    command = [
        str(Path(sys.executable).with_name("st")),
        "--config-file",
        str(CONFIG),
        "--no-color",
        "run",
        f"{leopard_server.url}/openapi.json",
        "--checks",
        "all",
        "--max-examples",
        str(EXAMPLES_PER_OPERATION),
        "--header",
        f"Authorization: Bearer {leopard_server.tokens['admin']}",
    ]
    if seed := os.environ.get("LEOPARD_TEST_SEED"):
        command += ["--seed", seed]
    done = subprocess.run(  # in tmp_path: st keeps a cache in its working directory
        command, cwd=tmp_path, capture_output=True, text=True, timeout=900, check=False
    )
    report = done.stdout + done.stderr
    assert done.returncode == 0, report[-12_000:]
    selected, tested = (
        re.search(r"Selected: (\d+)/(\d+)", report),
        re.search(r"Tested: (\d+)", report),
    )
    assert selected and tested, report[-2_000:]
    assert int(tested[1]) == int(selected[1]) == int(selected[2])  # every operation was tested
