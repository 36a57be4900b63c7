"""The UI's renderers: MuJoCo sped up but faithful; each clip rendered once, through the cache."""

from __future__ import annotations

import itertools
import threading
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from tests.webui.support import record_episode
from trainer.envs.ref import EnvRef
from trainer.envs.render import render_fragment
from webui.fast_render import FastRenderer
from webui.frames import clip_size, decode_clip
from webui.render_ahead import ClipRenderer
from webui.render_cache import ClipKey, FrameCache

CHEETAH = "leopard/HalfCheetah-v4"
CLIFF = "leopard/CliffWalking-v0"


def test_fast_mujoco_frames_match_the_environments_renderer() -> None:
    arrays = record_episode(CHEETAH, 12, seed=0)
    fast = FastRenderer(cues=False)
    frames = fast(CHEETAH, arrays, 4, 6, width=160, height=120)
    reference = render_fragment(CHEETAH, arrays, 4, 6, width=160, height=120)
    assert frames.shape == reference.shape == (7, 120, 160, 3)
    # Same body in the same pose: only shadows, reflections and edge smoothing differ.
    assert np.abs(frames.astype(int) - reference.astype(int)).mean() < 8
    # ... and the clip moves: consecutive frames differ.
    assert all(
        np.abs(a.astype(int) - b.astype(int)).mean() > 0.1 for a, b in itertools.pairwise(frames)
    )
    again = fast(CHEETAH, arrays, 4, 6, width=160, height=120)  # the kept renderer is reused
    assert np.array_equal(again, frames)


def test_fast_renderer_names_a_missing_array() -> None:
    arrays = record_episode(CHEETAH, 3, seed=0)
    del arrays["render_qvel"]
    with pytest.raises(ValueError, match="render_qvel"):
        FastRenderer()(CHEETAH, arrays, 0, 2, width=32, height=24)


def test_clip_renderer_renders_each_clip_once_and_serves_it_from_disk(tmp_path: Path) -> None:
    arrays = record_episode(CLIFF, 40, seed=3)
    calls: list[tuple[int, int]] = []
    fetches = []

    def counting_render(
        env_id: EnvRef | str,
        /,
        data: Mapping[str, np.ndarray],
        start: int,
        length: int,
        *,
        width: int,
        height: int,
    ) -> np.ndarray:
        calls.append((start, length))
        return render_fragment(env_id, data, start, length, width=width, height=height)

    def fetch() -> Mapping[str, np.ndarray]:
        fetches.append(threading.current_thread().name)
        return arrays

    width, height = clip_size(CLIFF, height=120)
    key = ClipKey(CLIFF, "trajectory", "1", 16, 16, width, height)
    renderer = ClipRenderer(FrameCache(tmp_path), render=counting_render)
    first, second = renderer.submit(key, CLIFF, fetch), renderer.submit(key, CLIFF, fetch)
    jpegs = first.result(timeout=60)
    assert second.result(timeout=60) == jpegs
    other = renderer.submit(ClipKey(CLIFF, "trajectory", "1", 0, 16, width, height), CLIFF, fetch)
    other.result(timeout=60)
    assert calls == [(16, 16), (0, 16)]
    assert len(fetches) == 1  # both fragments of one trajectory share one download
    frames = decode_clip(jpegs)
    assert frames.shape == (17, height, width, 3)
    expected = render_fragment(CLIFF, arrays, 16, 16, width=width, height=height)
    assert np.abs(frames.astype(int) - expected.astype(int)).mean() < 6  # JPEG, not a new picture

    restarted = ClipRenderer(FrameCache(tmp_path), render=counting_render)
    assert restarted.submit(key, CLIFF, fetch).result(timeout=60) == jpegs
    assert len(calls) == 2  # served from disk by a new renderer (a restarted UI)
    renderer.shutdown()
    restarted.shutdown()


def test_clip_sizes_keep_each_envs_aspect_and_fit_the_page() -> None:
    assert clip_size(CHEETAH) == (320, 240)
    assert clip_size("leopard/LunarLander-v0") == (360, 240)
    width, height = clip_size(CLIFF)
    assert width <= 474 and abs(width / height - 3.0) < 0.02
    with pytest.raises(ValueError, match="16 pixels"):
        clip_size(CHEETAH, height=8)
