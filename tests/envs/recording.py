"""Record trajectories of leopard envs in tests: the arrays the render contract promises."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium
import numpy as np

Policy = Callable[[gymnasium.Env[Any, Any], Any], Any]


@dataclass
class Recording:
    """One episode: its npz arrays, the live env's frames (if rendered) and its step infos."""

    arrays: dict[str, np.ndarray]
    frames: list[np.ndarray] = field(default_factory=list)
    infos: list[dict[str, Any]] = field(default_factory=list)
    terminated: list[bool] = field(default_factory=list)
    truncated: list[bool] = field(default_factory=list)


def random_policy(env: gymnasium.Env[Any, Any], observation: Any) -> Any:
    return env.action_space.sample()


def record(
    env: gymnasium.Env[Any, Any],
    *,
    seed: int,
    n_steps: int,
    policy: Policy = random_policy,
    frame: Callable[[gymnasium.Env[Any, Any]], np.ndarray] | None = None,
) -> Recording:
    """Run ``n_steps`` steps from ``reset(seed)`` (or until truncation) and collect the arrays.

    ``frame(env)``, when given, captures the live env's picture of each state reached.
    """
    env.action_space.seed(seed)
    observation, info = env.reset(seed=seed)
    observations, actions, rewards = [observation], [], []
    states = [info["render_state"]]
    recording = Recording(arrays={}, infos=[info])
    if frame is not None:
        recording.frames.append(frame(env))
    for _ in range(n_steps):
        action = policy(env, observation)
        observation, reward, terminated, truncated, step_info = env.step(action)
        observations.append(observation)
        actions.append(action)
        rewards.append(reward)
        states.append(step_info["render_state"])
        recording.infos.append(step_info)
        recording.terminated.append(terminated)
        recording.truncated.append(truncated)
        if frame is not None:
            recording.frames.append(frame(env))
        if terminated or truncated:
            break
    arrays = {
        "observations": np.asarray(observations),
        "actions": np.asarray(actions),
        "rewards": np.asarray(rewards, dtype=np.float64),
    }
    for name in states[0]:
        arrays[f"render_{name}"] = np.stack([state[name] for state in states])
    for name, value in info["render_constants"].items():
        arrays[f"render_{name}"] = np.asarray(value)
    recording.arrays = arrays
    return recording
