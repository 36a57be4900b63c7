"""LunarLander: game over and landing become absorbing -1/+1 steps; the horizon is 250."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import pytest
from gymnasium.envs.box2d.lunar_lander import heuristic

from tests.envs.recording import Policy, record

NOOP = 0


def land(env: gymnasium.Env[Any, Any], observation: Any) -> Any:
    return heuristic(env.unwrapped, observation)


def fall(env: gymnasium.Env[Any, Any], observation: Any) -> Any:
    return NOOP


def gymnasium_episode(seed: int, actions: np.ndarray) -> tuple[list[float], int]:
    """Rewards of the unmodified LunarLander-v3 on these actions, and its terminal step."""
    env = gymnasium.make("LunarLander-v3")
    env.reset(seed=seed)
    rewards = []
    for t, action in enumerate(actions):
        _, reward, terminated, _, _ = env.step(int(action))
        rewards.append(float(reward))
        if terminated:
            return rewards, t
    raise AssertionError("gymnasium's episode did not terminate")


@pytest.mark.parametrize(("policy", "outcome"), [(fall, -1.0), (land, 1.0)])
def test_after_game_over_or_landing_every_step_pays_minus_or_plus_one(
    policy: Policy, outcome: float
) -> None:
    env = gymnasium.make("leopard/LunarLander-v0")
    recording = record(env, seed=2, n_steps=250, policy=policy)
    rewards, observations = recording.arrays["rewards"], recording.arrays["observations"]
    original, end = gymnasium_episode(2, recording.arrays["actions"])
    assert original[end] == 100.0 * outcome  # gymnasium would stop here
    np.testing.assert_allclose(rewards[:end], original[:end])
    assert end < 200
    assert (rewards[end:] == outcome).all()
    # The lander is frozen from then on.
    assert (observations[end + 1 :] == observations[end + 1]).all()
    expected_outcome = "landed" if outcome > 0 else "crashed"
    assert env.get_wrapper_attr("outcome") == expected_outcome


def test_episodes_truncate_at_exactly_250_steps_and_never_terminate() -> None:
    env = gymnasium.make("leopard/LunarLander-v0")
    recording = record(env, seed=4, n_steps=400)
    assert len(recording.arrays["actions"]) == 250
    assert not any(recording.terminated)
    assert recording.truncated == [False] * 249 + [True]


def test_each_episode_records_the_seed_that_reproduces_it() -> None:
    env = gymnasium.make("leopard/LunarLander-v0")
    env.reset(seed=7)
    _, info = env.reset()  # the next episode draws a fresh seed, and says which
    seed = int(info["render_constants"]["seed"])
    assert seed != 7
    replay = gymnasium.make("leopard/LunarLander-v0")
    first = record(env, seed=seed, n_steps=60).arrays
    second = record(replay, seed=seed, n_steps=60).arrays
    np.testing.assert_array_equal(first["observations"], second["observations"])
    assert int(first["render_seed"]) == seed
