"""Training demonstrators: agents on the true reward, or on its negation (`trainer.demos`).

Kept apart from `trainer.demos` so that reading cached demonstrations needs neither torch nor
stable-baselines3.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Mapping
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from trainer.demos import AgentRun, Polarity
from trainer.envs.ref import EnvRef
from trainer.types import Trajectory


class NegatedReward(VecEnvWrapper):
    """Hands the agent the negated reward, to train a negative demonstrator."""

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> VecEnvStepReturn:
        observations, rewards, dones, infos = self.venv.step_wait()
        return observations, -rewards, dones, infos


class _KeepLatest(BaseCallback):
    """Keeps only the last ``keep`` completed training episodes (long runs make thousands)."""

    def __init__(self, recorder: Any, keep: int) -> None:
        super().__init__()
        self.recorder = recorder
        self.episodes: deque[Trajectory] = deque(maxlen=keep)

    def _on_step(self) -> bool:
        self.episodes.extend(self.recorder.pop_completed())
        return True


def train_demonstrator(
    env: EnvRef,
    polarity: Polarity,
    *,
    seed: int,
    training_steps: int,
    keep: int,
    score_episodes: int,
    agent: Mapping[str, Any] | None = None,
) -> AgentRun:
    """Train one agent on the (signed) true reward and keep its latest episodes."""
    from trainer.agent import agent_settings, make_agent
    from trainer.parts import seeded_vec_env
    from trainer.rollout import RecordTrajectories

    if polarity not in ("positive", "negative"):
        raise ValueError(f"polarity must be 'positive' or 'negative', got {polarity!r}")
    sign = 1.0 if polarity == "positive" else -1.0
    probe = env.make()
    n_envs = agent_settings(env.id, probe.action_space).n_envs
    probe.close()
    # The absorbing state's true reward is 0, so ending the agent's episode there (recorded
    # padded to the horizon) leaves its objective as it was and wastes no training step.
    recorder = RecordTrajectories(seeded_vec_env(env, n_envs, seed, early_end="tail_reward"))
    venv: VecEnv = recorder if sign > 0 else NegatedReward(recorder)
    # A copy: SB3 may keep and change what it is given, and the defaults table is shared.
    model = make_agent(env.id, venv, seed=seed, **copy.deepcopy(dict(agent or {})))
    kept = _KeepLatest(recorder, keep=max(keep, score_episodes))
    model.learn(total_timesteps=training_steps, callback=kept)
    venv.close()
    episodes = list(kept.episodes)
    if not episodes:
        raise RuntimeError(
            f"{training_steps} training steps completed no episode of {env.id}; train longer"
        )
    score = float(np.mean([sign * e.true_return for e in episodes[-score_episodes:]]))
    return AgentRun(seed=seed, score=score, latest=tuple(reversed(episodes[-keep:])))


def train_in_worker(**job: Any) -> AgentRun:
    """`train_demonstrator` in a worker process of its own."""
    import torch

    torch.set_num_threads(1)  # the workers share few cores; one thread each avoids contention
    return train_demonstrator(**job)
