"""Scripted CliffWalking walks: demonstrations for tests without training demonstrators."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import trainer.envs  # noqa: F401  (registers the leopard envs)
from trainer.types import Trajectory

CLIFF = "leopard/CliffWalking-v0"
UP, RIGHT, DOWN = 0, 1, 2


def scripted_walk(actions: list[int]) -> Trajectory:
    """The trajectory of ``actions`` taken from CliffWalking's start cell."""
    env = gym.make(CLIFF)
    observation, _ = env.reset(seed=0)
    observations, rewards = [observation], []
    for action in actions:
        observation, reward, *_ = env.step(action)
        observations.append(observation)
        rewards.append(reward)
    env.close()
    return Trajectory(np.array(observations), np.array(actions), np.array(rewards))
