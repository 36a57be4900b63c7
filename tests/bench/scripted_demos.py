"""Demonstrations for bench tests without training demonstrators: scripted CliffWalking walks."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

import trainer.envs  # noqa: F401  (registers the leopard envs)
from trainer.bench.methods import FeedbackAmounts
from trainer.bench.runner import Job
from trainer.types import DemonstrationSet, Ranking, Trajectory

UP, RIGHT, DOWN = 0, 1, 2


def _walk(actions: list[int]) -> Trajectory:
    env = gym.make("leopard/CliffWalking-v0")
    observation, _ = env.reset(seed=0)
    observations, rewards = [observation], []
    for action in actions:
        observation, reward, _, _, _ = env.step(action)
        observations.append(observation)
        rewards.append(reward)
    env.close()
    return Trajectory(np.array(observations), np.array(actions), np.array(rewards))


def cliff_demonstrations(env_id: str, amounts: FeedbackAmounts) -> DemonstrationSet:
    """Positives walk along the cliff edge to the goal (the k-th waits k steps first) and stay
    there; negatives step into the cliff again and again. Ranked by true return."""
    if env_id != "leopard/CliffWalking-v0":
        raise ValueError(f"scripted demonstrations exist for CliffWalking only, not {env_id}")
    horizon = 250
    positives = []
    for wait in range(max(amounts.n_pos_demos, 1)):
        path = [DOWN] * wait + [UP] + [RIGHT] * 11 + [DOWN]
        positives.append(_walk(path + [DOWN] * (horizon - len(path))))
    negatives = [
        _walk([UP, DOWN, RIGHT, *([RIGHT, UP, DOWN] * 83)][:horizon])
        for _ in range(amounts.n_neg_demos)
    ]
    order = np.argsort([-t.true_return for t in positives])
    return DemonstrationSet(
        positives=tuple(positives[i] for i in order),
        negatives=tuple(negatives),
        positive_ranking=Ranking(tuple((i,) for i in range(len(positives)))),
    )


def scripted_job(job: Job) -> dict[str, Any]:
    """`trainer.bench.job.run_job_with` on scripted demonstrations (module level: picklable)."""
    from trainer.bench.job import run_job_with

    return run_job_with(job, cliff_demonstrations)
