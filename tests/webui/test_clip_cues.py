"""Cues in the clips: the CliffWalking path walked so far; a ruler and start post for MuJoCo."""

from __future__ import annotations

import numpy as np

from tests.webui.support import record_episode
from webui.clip_cues import PATH_COLOUR, cell_centre, draw_cliff_paths
from webui.fast_render import FastRenderer

CHEETAH = "leopard/HalfCheetah-v4"
CLIFF = "leopard/CliffWalking-v0"


def is_path_colour(pixel: np.ndarray) -> bool:
    return bool(np.abs(pixel.astype(int) - np.asarray(PATH_COLOUR)).max() < 40)


def test_each_frame_shows_the_cells_walked_before_it() -> None:
    cells = [36, 24, 25, 26, 14]  # up, then right twice, then up
    frames = np.full((len(cells), 160, 480, 3), 255, dtype=np.uint8)
    drawn = draw_cliff_paths(frames, cells)
    for k in range(len(cells)):
        for j, cell in enumerate(cells[:k]):  # every earlier cell carries a dot
            x, y = cell_centre(cell, 480, 160)
            assert is_path_colour(drawn[k, round(y), round(x)]), (k, j)
        for cell in cells[k + 1 :]:  # cells not reached yet stay as they were
            if cell not in cells[: k + 1]:
                x, y = cell_centre(cell, 480, 160)
                assert (drawn[k, round(y), round(x)] == 255).all()
    assert (frames == 255).all()  # the input is left alone


def test_cliff_clips_from_the_ui_renderer_carry_the_path() -> None:
    arrays = record_episode(CLIFF, 20, seed=5)
    cells = np.asarray(arrays["observations"]).reshape(-1)
    frames = FastRenderer()(CLIFF, arrays, 2, 10, width=474, height=158)
    plain = FastRenderer(cues=False)(CLIFF, arrays, 2, 10, width=474, height=158)
    moved = [k for k in range(1, 11) if cells[2 + k] != cells[2]]
    assert moved, "the random walk never left its first cell"
    x, y = cell_centre(int(cells[2]), 474, 158)
    last = frames[-1, round(y), round(x)]
    assert is_path_colour(last) and not is_path_colour(plain[-1, round(y), round(x)])


def test_mujoco_clips_carry_a_start_post_and_ruler() -> None:
    arrays = record_episode(CHEETAH, 10, seed=0)
    with_cues = FastRenderer()(CHEETAH, arrays, 2, 6, width=160, height=120)
    without = FastRenderer(cues=False)(CHEETAH, arrays, 2, 6, width=160, height=120)
    assert with_cues.shape == without.shape == (7, 120, 160, 3)
    red = (with_cues[0, ..., 0] > 170) & (with_cues[0, ..., 1] < 80) & (with_cues[0, ..., 2] < 80)
    red_before = (without[0, ..., 0] > 170) & (without[0, ..., 1] < 80) & (without[0, ..., 2] < 80)
    assert red.sum() > 20 and red_before.sum() < red.sum() // 4  # the start post
    differs = np.abs(with_cues.astype(int) - without.astype(int)).max(axis=-1) > 30
    assert differs[0].sum() > red.sum()  # the ruler lines too
