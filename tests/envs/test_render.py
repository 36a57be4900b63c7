"""Any recorded fragment re-renders to the same frames in a fresh process, from its arrays."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest

from server.arrays import decode_npz, encode_npz
from tests.envs.recording import Recording, record
from trainer.envs.render import render_fragment

MUJOCO_SIZE = (160, 120)  # width, height; small keeps the test quick


def live_frame(env: gymnasium.Env[Any, Any]) -> np.ndarray:
    return np.asarray(env.render())


def live_mujoco_frame(env: gymnasium.Env[Any, Any]) -> np.ndarray:
    import mujoco

    # After mj_step the simulator's body positions lag one substep behind qpos; bring them to
    # the recorded state so the live picture is the picture of that state.
    mujoco.mj_forward(env.unwrapped.model, env.unwrapped.data)  # type: ignore[attr-defined]
    return np.asarray(env.render())


# env id, make kwargs, frame capture, steps recorded, fragment (start, length), frame size
CASES: list[tuple[str, dict[str, Any], Callable[..., np.ndarray], int, int, int, int, int]] = [
    ("leopard/CliffWalking-v0", {}, live_frame, 60, 20, 16, 768, 256),
    # long enough for the random lander to crash and freeze inside the fragment
    ("leopard/LunarLander-v0", {}, live_frame, 250, 60, 120, 600, 400),
    # software OpenGL draws MuJoCo at ~0.1 s a frame on CI: short fragments
    ("leopard/HalfCheetah-v4", {}, live_mujoco_frame, 12, 4, 8, *MUJOCO_SIZE),
    ("leopard/HalfCheetah-v5", {}, live_mujoco_frame, 8, 0, 8, *MUJOCO_SIZE),
    ("leopard/Ant-v4", {}, live_mujoco_frame, 12, 3, 8, *MUJOCO_SIZE),
]

RERENDER = """
import json, sys
import numpy as np
from server.arrays import decode_npz
from trainer.envs.render import render_fragment
for job in json.loads(sys.argv[1]):
    arrays = decode_npz(open(job["npz"], "rb").read())
    frames = render_fragment(job["env_id"], arrays, job["start"], job["length"],
                             width=job["width"], height=job["height"])
    np.save(job["out"], frames)
"""


@pytest.fixture(scope="module")
def recordings() -> dict[str, Recording]:
    result = {}
    for env_id, kwargs, frame, n_steps, _, _, width, height in CASES:
        if "HalfCheetah" in env_id or "Ant" in env_id:
            kwargs = {**kwargs, "width": width, "height": height}
        env = gymnasium.make(env_id, render_mode="rgb_array", **kwargs)
        result[env_id] = record(env, seed=11, n_steps=n_steps, frame=frame)
        env.close()
    return result


def test_fragments_rerender_identically_in_a_fresh_process(
    recordings: dict[str, Recording], tmp_path: Path
) -> None:
    jobs: list[dict[str, Any]] = []
    for env_id, _, _, _, start, length, width, height in CASES:
        npz = tmp_path / f"{env_id.replace('/', '_')}.npz"
        # Only what the npz format carries travels to the other process.
        npz.write_bytes(encode_npz(recordings[env_id].arrays))
        out = str(npz.with_suffix(".frames.npy"))
        jobs.append(
            dict(
                env_id=env_id,
                npz=str(npz),
                start=start,
                length=length,
                width=width,
                height=height,
                out=out,
            )
        )
    subprocess.run([sys.executable, "-c", RERENDER, json.dumps(jobs)], check=True)
    for job in jobs:
        frames = np.load(job["out"])
        live = np.stack(recordings[job["env_id"]].frames)
        expected = live[job["start"] : job["start"] + job["length"] + 1]
        assert frames.dtype == np.uint8
        assert frames.shape == (job["length"] + 1, job["height"], job["width"], 3)
        np.testing.assert_array_equal(frames, expected, err_msg=job["env_id"])
        assert len({f.tobytes() for f in frames}) > 1, "the fragment should show motion"


def test_lunar_lander_fragment_covers_the_frozen_end(recordings: dict[str, Recording]) -> None:
    rewards = recordings["leopard/LunarLander-v0"].arrays["rewards"]
    assert (rewards[100:180] == -1.0).any()  # so the re-render test above covers it


def test_frames_are_resized_to_the_requested_size(recordings: dict[str, Recording]) -> None:
    arrays = decode_npz(encode_npz(recordings["leopard/CliffWalking-v0"].arrays))
    frames = render_fragment("leopard/CliffWalking-v0", arrays, 3, 4, width=200, height=90)
    assert frames.shape == (5, 90, 200, 3)
    assert frames.dtype == np.uint8


@pytest.mark.parametrize(("start", "length"), [(-1, 3), (50, 11), (0, 61)])
def test_windows_outside_the_trajectory_are_rejected(
    recordings: dict[str, Recording], start: int, length: int
) -> None:
    arrays = recordings["leopard/CliffWalking-v0"].arrays
    with pytest.raises(ValueError, match="outside the trajectory's 60 steps"):
        render_fragment("leopard/CliffWalking-v0", arrays, start, length, width=64, height=64)


def test_missing_render_arrays_are_named(recordings: dict[str, Recording]) -> None:
    arrays = dict(recordings["leopard/HalfCheetah-v4"].arrays)
    del arrays["render_qvel"]
    with pytest.raises(ValueError, match="render_qvel"):
        render_fragment("leopard/HalfCheetah-v4", arrays, 0, 4, width=64, height=64)
