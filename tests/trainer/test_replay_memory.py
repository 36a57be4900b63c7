"""The replay buffer's size, computed without SB3, against the buffer SB3 really allocates."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from trainer.replay import LearntRewardReplayBuffer
from trainer.replay_memory import transition_bytes

SPACES: dict[str, gym.Space] = {
    "image": gym.spaces.Box(0, 255, (24, 32, 3), dtype=np.uint8),
    "vector float64": gym.spaces.Box(-np.inf, np.inf, (17,), dtype=np.float64),
    "discrete": gym.spaces.Discrete(48),
}


def allocated_bytes(buffer: LearntRewardReplayBuffer) -> int:
    return sum(v.nbytes for v in vars(buffer).values() if isinstance(v, np.ndarray))


@pytest.mark.parametrize("observations", SPACES)
@pytest.mark.parametrize("optimize", [False, True])
def test_the_computed_size_is_what_sb3_allocates(observations: str, optimize: bool) -> None:
    space = SPACES[observations]
    actions = gym.spaces.Box(-1.0, 1.0, (6,), dtype=np.float64)
    buffer = LearntRewardReplayBuffer(
        64,
        space,
        actions,
        device="cpu",
        optimize_memory_usage=optimize,
        handle_timeout_termination=not optimize,  # SB3 refuses both together
    )
    expected = 64 * transition_bytes(space, actions, optimize_memory_usage=optimize)
    assert allocated_bytes(buffer) == expected
