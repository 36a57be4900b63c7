"""Clips of envs beyond the paper's five: each render path re-renders a recorded fragment to the
same frames in a fresh process (and to the frames the live env showed), and replay notices an env
that does not reproduce its episodes, which therefore gets captured frames instead."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import pytest

from server.arrays import decode_npz, encode_npz, validate_trajectory
from tests.envs.recording import Recording, record
from trainer.envs.generic import CAPTURED_FRAME_SIZE, downscale
from trainer.envs.ref import EnvRef
from trainer.envs.render import render_fragment
from trainer.envs.render_generic import ReplayMismatch, replay
from trainer.envs.resolve import resolve_env
from trainer.envs.spec import array_spec

ROOT = Path(__file__).resolve().parents[2]
SIZE = (160, 120)  # MuJoCo frames are drawn at the asked size; small keeps the test quick


def live_frame(env: gymnasium.Env[Any, Any]) -> np.ndarray:
    return np.asarray(env.render()).copy()


def live_mujoco_frame(env: gymnasium.Env[Any, Any]) -> np.ndarray:
    import mujoco

    # After mj_step the body positions lag one substep behind qpos (see tests/envs/test_render).
    mujoco.mj_forward(env.unwrapped.model, env.unwrapped.data)  # type: ignore[attr-defined]
    return np.asarray(env.render()).copy()


def live_captured_frame(env: gymnasium.Env[Any, Any]) -> np.ndarray:
    return downscale(np.asarray(env.render()))


# --env, render path it must get, steps recorded, fragment (start, length)
CASES = [
    ("CartPole-v1", "replay", 40, 10, 12),  # classic control; terminates early: absorbing end
    ("FrozenLake-v1", "replay", 30, 1, 6),  # toy text, slippery: the env's own randomness
    ("BipedalWalker-v3", "replay", 30, 5, 8),  # Box2D
    ("Reacher-v5", "mujoco_state", 12, 3, 6),  # MuJoCo, a target in qpos
    ("Hopper-v5", "mujoco_state", 12, 2, 6),  # MuJoCo
    ("tests.support.any_envs:NoisyReach", "frames", 30, 5, 10),  # not deterministic
]
LIVE = {"replay": live_frame, "mujoco_state": live_mujoco_frame, "frames": live_captured_frame}

RERENDER = """
import json, sys
import numpy as np
from server.arrays import decode_npz
from trainer.envs.ref import EnvRef
from trainer.envs.render import render_fragment
for job in json.loads(sys.argv[1]):
    arrays = decode_npz(open(job["npz"], "rb").read())
    frames = render_fragment(EnvRef.from_dict(job["env"]), arrays, job["start"], job["length"],
                             width=job["width"], height=job["height"])
    np.save(job["out"], frames)
"""


def horizon_for(spec: str) -> int | None:
    return 40 if "any_envs" in spec else None


@pytest.fixture(scope="module")
def recorded() -> dict[str, tuple[EnvRef, Recording]]:
    result = {}
    for spec, path, n_steps, _, _ in CASES:
        env = resolve_env(spec, horizon=horizon_for(spec))
        size = {"width": SIZE[0], "height": SIZE[1]} if path == "mujoco_state" else {}
        instance = env.make(render_mode="rgb_array", **size)
        if path == "mujoco_state":
            # The free camera is placed at the first render: as the renderer does, from the
            # seed-0 initial state (see trainer.envs.render_generic.render_mujoco_state).
            instance.reset(seed=0)
            instance.render()
        recording = record(instance, seed=7, n_steps=n_steps, frame=LIVE[path])
        instance.close()
        # What the server would store: the arrays as uploaded, checked against the env's spec.
        recording.arrays = validate_trajectory(recording.arrays, array_spec(env))
        result[spec] = (env, recording)
    return result


@pytest.mark.parametrize(("spec", "path"), [(case[0], case[1]) for case in CASES])
def test_each_env_gets_the_cheapest_path_that_reproduces_it(
    recorded: dict[str, tuple[EnvRef, Recording]], spec: str, path: str
) -> None:
    env, recording = recorded[spec]
    assert env.render_path == path
    names = {"replay": "render_seed", "mujoco_state": "render_qpos", "frames": "render_frames"}
    # The trajectory itself records the path: its render arrays.
    assert names[path] in recording.arrays


def test_every_path_rerenders_the_live_frames_in_a_fresh_process(
    recorded: dict[str, tuple[EnvRef, Recording]], tmp_path: Path
) -> None:
    jobs: list[dict[str, Any]] = []
    for index, (spec, _, _, start, length) in enumerate(CASES):
        env, recording = recorded[spec]
        npz = tmp_path / f"case{index}.npz"
        npz.write_bytes(encode_npz(recording.arrays))  # only the npz travels
        height, width = recording.frames[0].shape[:2]
        jobs.append(
            dict(env=env.to_dict(), npz=str(npz), start=start, length=length,
                 width=width, height=height, out=str(npz.with_suffix(".npy")), spec=spec)
        )  # fmt: skip
    subprocess.run([sys.executable, "-c", RERENDER, json.dumps(jobs)], check=True, cwd=ROOT)
    for job in jobs:
        frames = np.load(job["out"])
        live = np.stack(recorded[job["spec"]][1].frames)
        expected = live[job["start"] : job["start"] + job["length"] + 1]
        np.testing.assert_array_equal(frames, expected, err_msg=job["spec"])
        assert len({f.tobytes() for f in frames}) > 1, f"{job['spec']}: the fragment should move"


def test_cartpole_falls_into_an_absorbing_state_that_lasts_to_the_horizon() -> None:
    env = resolve_env("CartPole-v1")
    instance = env.make()
    recording = record(instance, seed=3, n_steps=500, policy=lambda e, o: 0)  # always push left
    instance.close()
    rewards = recording.arrays["rewards"]
    assert len(rewards) == env.horizon == 500  # never terminated, truncated at the horizon
    fallen = int(np.argmax(rewards == 0))
    assert 5 < fallen < 50 and np.all(rewards[:fallen] == 1) and np.all(rewards[fallen:] == 0)
    observations = recording.arrays["observations"]
    assert np.all(observations[fallen + 1 :] == observations[fallen])
    assert not any(recording.terminated)


def test_captured_frames_are_downscaled() -> None:
    env = resolve_env("tests.support.any_envs:NoisyReach", horizon=10)
    spec = array_spec(env)
    height, width, channels = spec.render_arrays["frames"].shape
    assert max(height, width) <= CAPTURED_FRAME_SIZE and channels == 3
    assert spec.render_arrays["frames"].dtype == "uint8"


def test_replay_detects_an_env_that_does_not_reproduce_its_episode() -> None:
    deterministic = resolve_env("examples.reach:ReachTarget", horizon=30)
    assert deterministic.render_path == "replay"
    # Force the noisy env onto the replay path to see what replay makes of it.
    noisy = EnvRef(
        "tests-support-any_envs/NoisyReach",
        entry_point="tests.support.any_envs:NoisyReach",
        horizon=30,
        render_path="replay",
    )
    instance = noisy.make()
    recording = record(instance, seed=5, n_steps=30)
    instance.close()
    with pytest.raises(ReplayMismatch, match="does not replay deterministically"):
        replay(noisy, recording.arrays, 10, 5)
    # ...and resolving it chooses captured frames instead.
    assert resolve_env("tests.support.any_envs:NoisyReach", horizon=30).render_path == "frames"
    clean = replay(deterministic, _recorded(deterministic), 10, 5)
    assert len(clean) == 6


def _recorded(env: EnvRef) -> dict[str, np.ndarray]:
    instance = env.make()
    arrays = record(instance, seed=5, n_steps=30).arrays
    instance.close()
    return dict(decode_npz(encode_npz(arrays)))


def test_frames_keep_their_aspect_ratio_inside_the_asked_size() -> None:
    env = resolve_env("CartPole-v1")
    frames = render_fragment(env, _recorded(env), 0, 2, width=200, height=200)
    assert frames.shape == (3, 200, 200, 3)
    # CartPole draws 600x400: letterboxed into a square, white bands above and below.
    assert np.all(frames[:, :10] == 255) and np.all(frames[:, -10:] == 255)
    assert not np.all(frames[:, 100] == 255)
