"""The env package: registration, the per-env table and the array spec."""

from __future__ import annotations

import os
import subprocess
import sys

import gymnasium
import numpy as np
import pytest

from server.arrays import ArrayFormatError, validate_trajectory
from tests.envs.recording import record
from trainer.envs import ENV_IDS, array_spec, env_defaults
from trainer.envs.ref import EnvRef


def test_importing_the_envs_loads_neither_torch_nor_sb3_and_registers_every_id() -> None:
    script = (
        "import sys, gymnasium, trainer.envs\n"
        "heavy = [m for m in sys.modules if m.split('.')[0] in "
        "('torch', 'stable_baselines3', 'rl_zoo3')]\n"
        "ids = sorted(i for i in gymnasium.registry if i.startswith('leopard/'))\n"
        "print(heavy, ids)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    expected = sorted(
        [
            "leopard/CliffWalking-v0",
            "leopard/LunarLander-v0",
            "leopard/HalfCheetah-v4",
            "leopard/HalfCheetah-v5",
            "leopard/Ant-v4",
        ]
    )
    assert result.stdout.strip() == f"[] {expected}"


@pytest.mark.parametrize("env_id", ["leopard/CliffWalking-v0", "Pendulum-v1"])
def test_rendering_off_screen_logs_no_display_errors(env_id: str) -> None:
    # pygame on a machine without a display: with no SDL driver chosen it probes for one on
    # every frame and writes "error: XDG_RUNTIME_DIR is invalid" to stderr.
    script = (
        "import gymnasium, trainer.envs\n"
        f"env = gymnasium.make({env_id!r}, render_mode='rgb_array')\n"
        "env.reset(seed=0)\n"
        "print(env.render().shape)\n"
    )
    environment = {
        k: v for k, v in os.environ.items() if k not in ("SDL_VIDEODRIVER", "XDG_RUNTIME_DIR")
    }
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True, env=environment
    )
    assert result.stdout.strip().endswith(", 3)")  # a frame was drawn
    assert result.stderr == ""


@pytest.mark.parametrize(
    ("env_id", "horizon", "fragment_length", "rollout_steps", "algorithm"),
    [  # Appendix C, Table 3 of the paper
        ("leopard/CliffWalking-v0", 250, 16, 256_000, "PPO"),
        ("leopard/LunarLander-v0", 250, 32, 8_000_000, "PPO"),
        ("leopard/HalfCheetah-v4", 1000, 32, 2_000_000, "SAC"),
        ("leopard/HalfCheetah-v5", 1000, 32, 2_000_000, "SAC"),
        ("leopard/Ant-v4", 1000, 32, 4_000_000, "SAC"),
    ],
)
def test_defaults_follow_the_paper(
    env_id: str, horizon: int, fragment_length: int, rollout_steps: int, algorithm: str
) -> None:
    defaults = env_defaults(env_id)
    assert (defaults.horizon, defaults.fragment_length) == (horizon, fragment_length)
    assert (defaults.rollout_steps, defaults.algorithm) == (rollout_steps, algorithm)
    assert defaults.iterations == 8
    assert gymnasium.spec(env_id).max_episode_steps == horizon


def test_only_lunar_lander_gets_the_paper_entropy_bonus_and_cliff_walking_shaped_prefs() -> None:
    assert env_defaults("leopard/LunarLander-v0").agent == {"ent_coef": 0.05}
    assert env_defaults("leopard/HalfCheetah-v4").agent == {}
    assert [env_defaults(e).preference_reward for e in ENV_IDS] == ["shaped"] + ["true"] * 4


def test_unknown_env_ids_are_rejected_by_name() -> None:
    with pytest.raises(ValueError, match=r"unknown env 'CliffWalking-v1'.*leopard/Ant-v4"):
        env_defaults("CliffWalking-v1")
    with pytest.raises(ValueError, match="unknown env"):
        array_spec(EnvRef("leopard/Pong-v0"))


@pytest.mark.parametrize(
    ("env_id", "render_arrays"),
    [
        ("leopard/CliffWalking-v0", {}),
        ("leopard/LunarLander-v0", {"seed": ([], False, "int")}),
        ("leopard/HalfCheetah-v4", {"qpos": ([9], True, "float"), "qvel": ([9], True, "float")}),
        ("leopard/Ant-v4", {"qpos": ([15], True, "float"), "qvel": ([14], True, "float")}),
    ],
)
def test_array_spec_declares_the_render_contract_and_accepts_recorded_episodes(
    env_id: str, render_arrays: dict[str, tuple[list[int], bool, str]]
) -> None:
    spec = array_spec(EnvRef(env_id))
    declared = {k: (v.shape, v.per_step, v.dtype) for k, v in spec.render_arrays.items()}
    assert declared == render_arrays
    assert spec.horizon == env_defaults(env_id).horizon
    env = gymnasium.make(env_id)
    arrays = record(env, seed=3, n_steps=40).arrays
    env.close()
    canonical = validate_trajectory(arrays, spec)
    assert set(canonical) == set(arrays)
    if render_arrays:
        first = next(iter(render_arrays))
        broken = {**arrays, f"render_{first}": np.zeros((2, 2))}
        with pytest.raises(ArrayFormatError, match=f"render_{first}"):
            validate_trajectory(broken, spec)


@pytest.mark.parametrize(
    ("env_id", "positive", "negative"),
    [  # n_selected of the paper's Figures 6 and 7
        ("leopard/CliffWalking-v0", 4, 8),
        ("leopard/LunarLander-v0", 8, 8),
        ("leopard/HalfCheetah-v4", 4, 8),
        ("leopard/Ant-v4", 8, 4),
    ],
)
def test_demonstrations_select_the_papers_number_of_agents(
    env_id: str, positive: int, negative: int
) -> None:
    defaults = env_defaults(env_id)
    assert (defaults.demo("positive").n_selected, defaults.demo("negative").n_selected) == (
        positive,
        negative,
    )
    with pytest.raises(ValueError, match="polarity"):
        defaults.demo("neutral")  # type: ignore[arg-type]
