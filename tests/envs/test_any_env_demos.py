"""`leopard demos make` for an env beyond the paper's: demonstrators trained on its own reward,
files the server accepts, and a set the oracle finds again from the server's registration."""

from __future__ import annotations

from pathlib import Path

from server.arrays import validate_trajectory
from tests.envs.test_any_env_errors import leopard
from trainer.demos import find_demo_sets
from trainer.envs.ref import EnvRef
from trainer.envs.resolve import resolve_env
from trainer.envs.spec import array_spec

SPEC = "examples.reach:ReachTarget"


def test_demos_make_writes_ranked_demonstrations_the_oracle_finds(tmp_path: Path) -> None:
    out = tmp_path / "demos"
    result = leopard(
        "demos", "make", "--env", SPEC, "--horizon", "20", "--polarity", "positive",
        "--n", "3", "--out", str(out), "--n-agents", "1", "--n-selected", "1",
        "--training-steps", "2048", "--workers", "1",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    env = resolve_env(SPEC, horizon=20)
    # What the oracle makes of the server's registration of the same env.
    registered = EnvRef.from_registration(
        gym_id=env.id, kwargs={}, entry_point=env.entry_point, env_package=None,
        horizon=20, render_path=str(env.render_path),
    )  # fmt: skip
    (demo_set,) = find_demo_sets(out, registered)
    assert len(demo_set.paths) == 3
    spec = array_spec(env)
    for index in range(3):
        arrays = validate_trajectory(demo_set.arrays(index), spec)  # as the server checks them
        assert len(arrays["actions"]) == 20
        assert "render_seed" in arrays  # replayable clips
    returns = list(demo_set.returns)
    assert [returns[i] for tier in demo_set.tiers for i in tier] == sorted(returns, reverse=True)
