"""The memory an off-policy agent's replay buffer takes, known before the agent is built.

SB3 allocates the whole buffer when it builds the agent (numpy zeros: pages are touched as it
fills), and every checkpoint pickles all of it. A zoo ``buffer_size`` chosen for small vector
observations can need more than the machine has once the observations are images (CarRacing-v3:
300 000 transitions of 96x96x3 pixels, stored twice, 16.6 GB); unchecked, that shows up
iterations later as an out-of-memory kill or a full disk. Computed here without importing torch
or SB3, array by array as `stable_baselines3.common.buffers.ReplayBuffer` allocates them.
"""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym
import numpy as np

SB3_BUFFER_SIZE = 1_000_000  # SB3's default buffer_size for SAC
# rewards, dones and timeouts (float32 each), and our absorbed-step counts (int64)
_PER_TRANSITION_SCALARS = 3 * 4 + 8


def _space_bytes(space: gym.Space) -> int:
    """Bytes of one stored value of ``space`` (as SB3's buffers shape and type it)."""
    if isinstance(space, gym.spaces.Discrete):
        return np.dtype(space.dtype).itemsize  # shape (1,)
    if isinstance(space, gym.spaces.MultiDiscrete):
        return len(space.nvec) * np.dtype(space.dtype).itemsize
    if isinstance(space, gym.spaces.Box | gym.spaces.MultiBinary):
        return int(np.prod(space.shape)) * np.dtype(space.dtype).itemsize
    if isinstance(space, gym.spaces.Dict):
        return sum(_space_bytes(sub) for sub in space.spaces.values())
    raise TypeError(f"no replay-buffer size for a {type(space).__name__} space")


def _action_bytes(space: gym.Space) -> int:
    """SB3 stores float64 actions as float32; other types as they are."""
    dtype = np.float32 if space.dtype is None or space.dtype == np.float64 else space.dtype
    size = int(np.prod(space.shape)) if space.shape else 1
    return size * np.dtype(dtype).itemsize


def transition_bytes(
    observation_space: gym.Space, action_space: gym.Space, *, optimize_memory_usage: bool = False
) -> int:
    """Bytes one transition takes in the buffer: the observation (and the next one, unless
    ``optimize_memory_usage``), the action, and the per-step scalars."""
    copies = 1 if optimize_memory_usage else 2
    return (
        copies * _space_bytes(observation_space)
        + _action_bytes(action_space)
        + _PER_TRANSITION_SCALARS
    )


def available_memory_bytes() -> int | None:
    """Memory the system can give a new process now (Linux ``MemAvailable``); None unknown."""
    meminfo = Path("/proc/meminfo")
    if meminfo.exists():
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def gigabytes(n_bytes: float) -> str:
    return f"{n_bytes / 1e9:.1f} GB"
