"""Off-screen rendering throughput of the UI for a 32-step HalfCheetah fragment.

Compares, in the same process, at the UI's clip size (320x240 by default):

- baseline: a plain `mujoco.Renderer` loop with default settings (one renderer, made before the
  clock starts; per state: restore qpos/qvel, mj_forward, update_scene on the tracking camera,
  render);
- the UI: `webui.fast_render.FastRenderer` (no shadows, reflections or multisampling, renderer
  kept between fragments), the renderer the web UI actually uses.

Prints frames per second of each and their ratio (goal: >= 4). Run:
``MUJOCO_GL=egl python benchmarks/bench_render.py [--fragments 5] [--width 320 --height 240]``.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium
import mujoco
import numpy as np

import trainer.envs  # noqa: F401  (registers the leopard ids)
from trainer.envs.mujoco import TRACKING_CAMERA
from webui.fast_render import FastRenderer

ENV_ID = "leopard/HalfCheetah-v4"
STEPS = 32


def record_trajectory(n_steps: int, seed: int) -> dict[str, np.ndarray]:
    """Random-action HalfCheetah states: ``render_qpos [n+1, nq]``, ``render_qvel [n+1, nv]``."""
    env = gymnasium.make(ENV_ID)
    env.action_space.seed(seed)
    _, info = env.reset(seed=seed)
    qpos, qvel = [info["render_state"]["qpos"]], [info["render_state"]["qvel"]]
    actions = []
    for _ in range(n_steps):
        action = env.action_space.sample()
        _, _, _, _, info = env.step(action)
        actions.append(action)
        qpos.append(info["render_state"]["qpos"])
        qvel.append(info["render_state"]["qvel"])
    env.close()
    return {
        "actions": np.asarray(actions),
        "observations": np.zeros((n_steps + 1, 17)),
        "render_qpos": np.asarray(qpos),
        "render_qvel": np.asarray(qvel),
    }


class Baseline:
    """The plain loop: one default `mujoco.Renderer`, made once and reused (the fair baseline)."""

    def __init__(self, width: int, height: int) -> None:
        env = gymnasium.make(ENV_ID)
        self.model = env.unwrapped.model  # type: ignore[attr-defined]
        env.close()
        self.renderer = mujoco.Renderer(self.model, height=height, width=width)

    def __call__(self, arrays: dict[str, np.ndarray], start: int) -> np.ndarray:
        data = mujoco.MjData(self.model)
        frames = []
        for t in range(start, start + STEPS + 1):
            data.qpos[:] = arrays["render_qpos"][t]
            data.qvel[:] = arrays["render_qvel"][t]
            mujoco.mj_forward(self.model, data)
            self.renderer.update_scene(data, camera=TRACKING_CAMERA)
            frames.append(self.renderer.render().copy())
        return np.stack(frames)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--fragments", type=int, default=5)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--height", type=int, default=240)
    args = parser.parse_args()
    arrays = record_trajectory(STEPS * args.fragments, seed=0)
    starts = [STEPS * i for i in range(args.fragments)]
    fast = FastRenderer()
    baseline = Baseline(args.width, args.height)
    fast(ENV_ID, arrays, 0, STEPS, width=args.width, height=args.height)  # warm-up, both sides
    baseline(arrays, 0)

    timings = {"baseline": 0.0, "ui": 0.0}
    for start in starts:  # interleaved, so both see the same machine load
        began = time.perf_counter()
        reference = baseline(arrays, start)
        timings["baseline"] += time.perf_counter() - began
        began = time.perf_counter()
        frames = fast(ENV_ID, arrays, start, STEPS, width=args.width, height=args.height)
        timings["ui"] += time.perf_counter() - began
        assert frames.shape == reference.shape == (STEPS + 1, args.height, args.width, 3)
    n_frames = args.fragments * (STEPS + 1)
    fps = {name: n_frames / seconds for name, seconds in timings.items()}
    difference = np.abs(frames.astype(int) - reference.astype(int)).mean()
    print(f"{args.fragments} fragments of {STEPS} steps at {args.width}x{args.height}")
    print(f"baseline (default mujoco.Renderer): {fps['baseline']:.1f} frames/s")
    print(f"ui (FastRenderer):                  {fps['ui']:.1f} frames/s")
    print(f"mean abs pixel difference of the last fragment: {difference:.1f} / 255")
    print(f"ratio ui/baseline: {fps['ui'] / fps['baseline']:.2f} (goal >= 4)")


if __name__ == "__main__":
    main()
