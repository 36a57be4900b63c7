"""Recording trajectories from a vectorised environment, with render state and true rewards.

`EpisodeRecorder` turns the SB3 VecEnv stream (observations, actions, infos, auto-resets) into
`Trajectory` objects; `RecordTrajectories` applies it to every step an agent takes while it
learns, and `collect_trajectories` runs a policy (or random actions) for a number of steps.

The ground-truth reward is ``info["true_reward"]`` when a learnt-reward wrapper sits outside
the recorder, and the env's reward otherwise. Render arrays come from the leopard env contract:
``info["render_state"]`` per state and ``info["render_constants"]`` on reset. An episode that
ended early without its absorbed tail (``info["absorbed_steps"]``, `trainer.envs.generic`) is
recorded as the fixed-horizon env would have run it: padded to the horizon in the absorbing
state.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from trainer.interrupt import StopRequested
from trainer.types import Trajectory


class _Episode:
    """The growing record of one environment's current episode."""

    def __init__(self, observation: Any, reset_info: dict[str, Any]) -> None:
        self.observations = [np.asarray(observation)]
        self.actions: list[np.ndarray] = []
        self.rewards: list[float] = []
        self.render_steps = {
            k: [np.asarray(v)] for k, v in reset_info.get("render_state", {}).items()
        }
        self.constants = {
            k: np.asarray(v) for k, v in reset_info.get("render_constants", {}).items()
        }

    def add(self, action: Any, reward: float, observation: Any, info: dict[str, Any]) -> None:
        self.actions.append(np.asarray(action))
        self.rewards.append(float(info.get("true_reward", reward)))
        self.observations.append(np.asarray(observation))
        for name, value in info.get("render_state", {}).items():
            self.render_steps.setdefault(name, []).append(np.asarray(value))

    def pad_absorbed(self, steps: int, action: Any) -> None:
        """Append ``steps`` steps in the absorbing state: the final observation and render
        state repeat, the true reward is 0, the action is ``action``."""
        for _ in range(steps):
            self.actions.append(np.asarray(action))
            self.rewards.append(0.0)
            self.observations.append(self.observations[-1])
            for rows in self.render_steps.values():
                rows.append(rows[-1])

    def to_trajectory(self) -> Trajectory:
        render = {name: np.stack(rows) for name, rows in self.render_steps.items()}
        render.update(self.constants)
        return Trajectory(
            observations=np.stack(self.observations),
            actions=np.stack(self.actions),
            rewards=np.asarray(self.rewards),
            render=render,
        )


def _reset_infos(venv: VecEnv) -> list[dict[str, Any]]:
    # Wrappers keep their own (empty) reset_infos; the innermost VecEnv holds the real ones.
    return list(venv.unwrapped.reset_infos)


class EpisodeRecorder:
    """Builds trajectories from a VecEnv's steps; one episode buffer per environment."""

    def __init__(self, num_envs: int) -> None:
        self.num_envs = num_envs
        self._episodes: list[_Episode | None] = [None] * num_envs

    def on_reset(self, observations: Any, reset_infos: list[dict[str, Any]]) -> None:
        """Start every environment's episode afresh (unfinished ones are dropped)."""
        self._episodes = [_Episode(observations[i], reset_infos[i]) for i in range(self.num_envs)]

    def on_step(
        self,
        actions: np.ndarray,
        observations: Any,
        rewards: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
        reset_infos: list[dict[str, Any]],
    ) -> list[Trajectory]:
        """Record one vector step; returns the episodes it completed."""
        finished = []
        for i in range(self.num_envs):
            episode = self._episodes[i]
            if episode is None:
                raise RuntimeError("EpisodeRecorder.on_reset must be called before on_step")
            reached = infos[i]["terminal_observation"] if dones[i] else observations[i]
            episode.add(actions[i], rewards[i], reached, infos[i])
            if dones[i] and infos[i].get("absorbed_steps"):
                episode.pad_absorbed(infos[i]["absorbed_steps"], infos[i]["absorbing_action"])
            if dones[i]:
                finished.append(episode.to_trajectory())
                self._episodes[i] = _Episode(observations[i], reset_infos[i])
        return finished


class RecordTrajectories(VecEnvWrapper):
    """Records every completed episode that passes through; `pop_completed` hands them over."""

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self.recorder = EpisodeRecorder(venv.num_envs)
        self._completed: list[Trajectory] = []
        self._actions: np.ndarray | None = None

    def reset(self) -> Any:
        observations = self.venv.reset()
        self.recorder.on_reset(observations, _reset_infos(self.venv))
        return observations

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, dones, infos = self.venv.step_wait()
        assert self._actions is not None
        self._completed += self.recorder.on_step(
            self._actions, observations, rewards, dones, infos, _reset_infos(self.venv)
        )
        return observations, rewards, dones, infos

    def pop_completed(self) -> list[Trajectory]:
        """The episodes completed since the last call, oldest first."""
        completed, self._completed = self._completed, []
        return completed


def random_actions(space: gym.Space, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` uniform actions from a Box (finite bounds), Discrete, MultiDiscrete or
    MultiBinary space."""
    if isinstance(space, gym.spaces.Discrete):
        return rng.integers(int(space.start), int(space.start + space.n), size=count)
    if isinstance(space, gym.spaces.MultiDiscrete):
        return rng.integers(0, space.nvec, size=(count, *space.nvec.shape))
    if isinstance(space, gym.spaces.MultiBinary):
        return rng.integers(0, 2, size=(count, *space.shape)).astype(np.int8)
    if isinstance(space, gym.spaces.Box):
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise ValueError("random actions need a Box with finite bounds")
        return rng.uniform(space.low, space.high, size=(count, *space.shape)).astype(space.dtype)
    raise ValueError(
        f"random actions need a Box, Discrete, MultiDiscrete or MultiBinary space, got {space}"
    )


def collect_trajectories(
    venv: VecEnv,
    policy: BaseAlgorithm | None,
    n_steps: int,
    *,
    deterministic: bool = False,
    rng: np.random.Generator | None = None,
    stop: threading.Event | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[Trajectory]:
    """Reset ``venv`` and run ``policy`` for about ``n_steps`` environment steps.

    Args:
        venv: the vectorised environment (leopard envs report render state in their infos).
        policy: an SB3 model, or None for uniformly random actions.
        n_steps: total environment steps over all environments (rounded up to whole vector
            steps).
        deterministic: use the policy's deterministic action.
        rng: draws the random actions (required when ``policy`` is None).
        stop: once set, collection ends with `StopRequested` (nothing is returned).
        progress: called as ``progress(steps_done, steps)`` about every 1% of the steps and
            at the end (a long first phase shows how far it is).

    Returns:
        The completed episodes, in the order they finished; unfinished ones are dropped.
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    if policy is None and rng is None:
        raise ValueError("random rollouts need an rng")
    recorder = EpisodeRecorder(venv.num_envs)
    observations = venv.reset()
    recorder.on_reset(observations, _reset_infos(venv))
    finished: list[Trajectory] = []
    vector_steps = -(-n_steps // venv.num_envs)
    report_every = max(vector_steps // 100, 1)
    for step in range(1, vector_steps + 1):
        if stop is not None and stop.is_set():
            raise StopRequested("stopped during rollouts")
        if policy is None:
            assert rng is not None
            actions = random_actions(venv.action_space, venv.num_envs, rng)
        else:
            actions, _ = policy.predict(observations, deterministic=deterministic)  # type: ignore[arg-type]
        observations, rewards, dones, infos = venv.step(actions)
        finished += recorder.on_step(
            actions, observations, rewards, dones, infos, _reset_infos(venv)
        )
        if progress is not None and (step % report_every == 0 or step == vector_steps):
            progress(step * venv.num_envs, vector_steps * venv.num_envs)
    return finished
