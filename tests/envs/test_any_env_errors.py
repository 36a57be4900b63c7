"""Bad ``--env`` input: one clear line on stderr, exit 2, and nothing registered on the server.

Each case runs a real ``leopard trainer`` against a real server (and ``leopard up`` and
``leopard demos make`` for one case each); afterwards the server must hold no env.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.server_process import ServerProcess

ROOT = Path(__file__).resolve().parents[2]

# (arguments after --env, words the one line must contain)
# fmt: off
CASES = {
    "unknown id": (["CartPoel-v1"], ["unknown env 'CartPoel-v1'", "CartPole-v1"]),
    "module that fails to import": (
        ["no_such_module.envs:Thing"], ["cannot import", "no_such_module"]
    ),
    "class missing from its module": (["examples.reach:NoSuchEnv"], ["has no class 'NoSuchEnv'"]),
    "unsupported space": (
        ["tests.support.any_envs:TextObservations"],
        ["unsupported observation space", "Text"],
    ),
    "no rgb_array rendering": (
        ["tests.support.any_envs:NoFrames", "--horizon", "10"], ["rgb_array"]
    ),
    "kwargs not JSON": (
        ["CartPole-v1", "--env-kwargs", "{gravity: 1}"], ["--env-kwargs is not valid JSON"]
    ),
    "kwargs the env rejects": (
        ["CartPole-v1", "--env-kwargs", '{"gravity_of_mars": 3.7}'],
        ["CartPole-v1 rejected --env-kwargs", "gravity_of_mars"],
    ),
    "no horizon": (["examples.reach:ReachTarget"], ["no max_episode_steps", "--horizon"]),
}
# fmt: on


def leopard(*args: str, token: str | None = None) -> subprocess.CompletedProcess[str]:
    environment = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": "egl"}
    if token:
        environment["LEOPARD_TOKEN"] = token
    return subprocess.run(
        [sys.executable, "-m", "leopard.cli", *args],
        cwd=ROOT,
        env=environment,
        capture_output=True,
        text=True,
        timeout=180,
    )


def error_lines(stderr: str) -> list[str]:
    """stderr without the warnings libraries print while importing."""
    return [line for line in stderr.splitlines() if "error" in line.lower()]


@pytest.mark.parametrize("case", CASES)
def test_the_trainer_refuses_a_bad_env_with_one_line_and_registers_nothing(
    module_server: ServerProcess, case: str
) -> None:
    env_args, words = CASES[case]
    result = leopard(
        "trainer", "--server", module_server.url, "--env", *env_args,
        token=module_server.tokens["trainer"],
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    lines = error_lines(result.stderr)
    assert len(lines) == 1, result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    assert module_server.client("trainer").list_envs() == []


def test_leopard_up_refuses_a_bad_env_before_it_creates_anything(tmp_path: Path) -> None:
    data_dir = tmp_path / "data"
    result = leopard("up", "--env", "CartPoel-v1", "--data-dir", str(data_dir), "--port", "18190")
    assert result.returncode == 2
    assert error_lines(result.stderr) == [
        line for line in result.stderr.splitlines() if line.startswith("leopard up: error:")
    ]
    assert "unknown env 'CartPoel-v1'" in result.stderr
    assert not data_dir.exists()  # no database, no tokens, no process started


def test_demos_make_refuses_an_unsupported_space(tmp_path: Path) -> None:
    result = leopard(
        "demos", "make", "--env", "tests.support.any_envs:TextObservations",
        "--polarity", "positive", "--n", "1", "--out", str(tmp_path / "demos"),
    )  # fmt: skip
    assert result.returncode == 2
    assert "unsupported observation space" in result.stderr
    assert not (tmp_path / "demos").exists()
