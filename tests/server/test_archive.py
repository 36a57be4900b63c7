"""Export one env's whole feedback, import it into another database, export again: same bytes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from server.client import LeopardAPIError
from tests.server.helpers import must, new_env, trajectory
from tests.support.server_process import ServerProcess, running_server, temporary_database


def _run_name(env: str) -> str:
    return "run-" + env.split("-")[1]


def _fill(server: ServerProcess) -> str:
    """An env with trajectories, answered and open queries, demos, rankings and a run."""
    trainer = server.client("trainer")
    env = new_env(trainer)
    stored = [
        trainer.upload_trajectory(env, trajectory(20, seed=i), run="r0", iteration=i)
        for i in range(3)
    ]
    for i in range(4):
        trainer.create_query(
            env,
            (stored[i % 3].id, i, 8),
            (stored[(i + 1) % 3].id, 0, 8),
            priority=float(i),
            answers_wanted=2,
        )
    for name in ("ann", "ben"):
        labeller = server.client(server.token("labeller", name))
        for _ in range(3):
            lease = must(labeller.lease_query(env))
            labeller.answer_query(lease.query_id, "a" if name == "ann" else "b", seconds=1.5)
    labeller = server.client("labeller")
    demos = [
        labeller.upload_demonstration(env, "positive", trajectory(10, seed=10 + i), note=f"d{i}")
        for i in range(3)
    ]
    labeller.put_ranking(env, "positive", [[demos[0].id], [demos[1].id, demos[2].id]])
    labeller.delete_demonstration(demos[1].id)
    trainer.put_run(_run_name(env), env=env, phase="agent", iteration=2, metrics=[{"loss": 0.5}])
    return env


def test_export_import_round_trip_is_exact(leopard_server: ServerProcess, tmp_path: Path) -> None:
    env = _fill(leopard_server)
    admin = leopard_server.client("admin")
    archive = admin.export_env(env)
    with pytest.raises(LeopardAPIError) as error:
        admin.import_archive(archive)
    assert error.value.status_code == 409

    with temporary_database(tmp_path) as url, running_server(url) as other:
        result = other.client("admin").import_archive(archive)
        assert result.counts["answers"] == 6 and result.counts["demonstrations"] == 3
        assert other.client("admin").export_env(env) == archive
        trainer, labeller = other.client("trainer"), other.client("labeller")
        feed = trainer.feedback(env).items
        kinds = [item.kind for item in feed]
        assert kinds.count("preference") == 6 and kinds[-1] == "ranking"
        original = leopard_server.client("trainer").feedback(env).items
        assert [i.kind for i in original] == kinds
        ranking = must(labeller.get_ranking(env, "positive"))
        assert len(ranking.tiers) == 2 and len(ranking.tiers[1]) == 1
        first = must(feed[0].preference)
        arrays = labeller.get_trajectory_arrays(first.fragment_a.trajectory_id)
        assert arrays["observations"].shape == (21, 3)
        assert trainer.get_run(_run_name(env)).metrics == [{"loss": 0.5}]
        stats = trainer.labeller_stats(env)
        assert {s.labeller: s.answers for s in stats.labellers} == {"ann": 3, "ben": 3}


def test_cli_import_reads_an_archive(leopard_server: ServerProcess, tmp_path: Path) -> None:
    env = _fill(leopard_server)
    path = tmp_path / "env.zip"
    path.write_bytes(leopard_server.client("admin").export_env(env))
    with temporary_database(tmp_path) as url:
        command = [sys.executable, "-m", "leopard.cli", "import", str(path), "--db", url]
        done = subprocess.run(command, capture_output=True, text=True, check=False, timeout=120)
        assert done.returncode == 0, done.stderr
        assert env in done.stdout
        again = subprocess.run(command, capture_output=True, text=True, check=False, timeout=120)
        assert again.returncode == 2 and "already exists" in again.stderr


def test_stats_measure_agreement_on_shared_queries(leopard_server: ServerProcess) -> None:
    env = _fill(leopard_server)
    stats = leopard_server.client("trainer").labeller_stats(env)
    # ann always says "a", ben always "b": on every shared query they disagree.
    by_name = {s.labeller: s for s in stats.labellers}
    assert by_name["ann"].median_seconds == 1.5
    assert by_name["ann"].shared_pairs == by_name["ben"].shared_pairs == 3
    assert stats.agreement == 0.0
    assert np.isclose(by_name["ann"].agreement or 0.0, 0.0)
