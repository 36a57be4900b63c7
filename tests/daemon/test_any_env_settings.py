"""The settings a trainer infers for an env beyond the paper's are printed at start, each with
where it came from, and a flag or the config file overrides any of them (a real ``leopard
trainer`` against a real server; ``--no-register`` stops it right after the checks)."""

from __future__ import annotations

from pathlib import Path

from tests.envs.test_any_env_errors import leopard
from tests.support.server_process import ServerProcess


def settings_lines(server: ServerProcess, *args: str) -> list[str]:
    result = leopard(
        "trainer", "--server", server.url, "--no-register", *args,
        token=server.tokens["trainer"],
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert "is not registered on the server" in result.stderr
    return [line.removeprefix("leopard trainer: ").strip() for line in result.stdout.splitlines()]


def test_cartpole_gets_ppo_the_zoo_and_its_max_episode_steps(module_server: ServerProcess) -> None:
    lines = settings_lines(module_server, "--env", "CartPole-v1")
    assert (
        "horizon 500 (max_episode_steps); early termination becomes an absorbing state "
        "until the horizon" in lines
    )
    assert (
        "algorithm PPO (from the action space), agent hyperparameters: RL Zoo CartPole-v1" in lines
    )
    assert (
        "early_end tail_reward (default for envs beyond the paper's): the agent's episode ends "
        "at the real termination and is paid there the learnt reward of the absorbed steps "
        "left, discounted; the trajectories stay horizon long" in lines
    )
    assert "fragment_length 32 (inferred: 32 or the horizon)" in lines
    assert "rollout_steps 100000 (RL Zoo n_timesteps)" in lines
    assert "iterations 8 (the paper's 8)" in lines
    assert "clips: replay" in lines


def test_flags_and_the_config_file_override_what_was_inferred(
    module_server: ServerProcess, tmp_path: Path
) -> None:
    config = tmp_path / "trainer.toml"
    config.write_text("horizon = 50\nfragment_length = 10\n")
    lines = settings_lines(
        module_server, "--env", "Pendulum-v1", "--config", str(config), "--rollout-steps", "9000"
    )
    assert (
        "algorithm SAC (from the action space), agent hyperparameters: RL Zoo Pendulum-v1" in lines
    )
    assert any(line.startswith("horizon 50 (config file)") for line in lines), lines
    assert "fragment_length 10 (config file)" in lines
    assert "rollout_steps 9000 (command line)" in lines
    assert any(line.startswith("early_end tail_reward (default") for line in lines), lines
    lines = settings_lines(module_server, "--env", "Pendulum-v1", "--early-end", "absorb")
    assert (
        "early_end absorb (command line): the agent steps through the absorbing state until "
        "the horizon" in lines
    )
    lines = settings_lines(module_server, "--env", "Pendulum-v1", "--horizon", "80")
    assert any(line.startswith("horizon 80 (command line)") for line in lines), lines
    assert "rollout_steps 20000 (RL Zoo n_timesteps)" in lines


def test_an_env_the_zoo_lacks_gets_sb3_defaults(module_server: ServerProcess) -> None:
    lines = settings_lines(module_server, "--env", "examples.reach:ReachTarget", "--horizon", "40")
    assert (
        "algorithm PPO (from the action space), agent hyperparameters: SB3 defaults (not in RL Zoo)"
        in lines
    )
    assert "rollout_steps 256000 (default)" in lines
    assert (
        "env examples-reach/ReachTarget: gymnasium id examples-reach/ReachTarget, "
        "entry point examples.reach:ReachTarget" in lines
    )
