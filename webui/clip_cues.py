"""Cues drawn into clips so a person can judge progress, not just the current picture.

- CliffWalking: the path walked so far in the fragment, as a line through the cells visited and
  a dot on each, over the env's own picture.
- MuJoCo locomotion (HalfCheetah, Ant): ruler lines on the ground every metre (every fifth one
  darker), fixed to the world so they pass under the body as it runs, and a red post where the
  fragment started. Both clips of a pair use the same tracking camera at the same size, so they
  are framed alike.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw

CLIFF_ROWS, CLIFF_COLS = 4, 12
PATH_COLOUR = (30, 90, 220)
RULER_EVERY = 1.0  # metres between ruler lines
RULER_MARGIN = 6.0  # metres of ruler beyond the body's positions in the fragment
RULER_RGBA = (1.0, 0.85, 0.1, 1.0)  # yellow reads on both the black and the light squares
RULER_MAJOR_RGBA = (1.0, 0.55, 0.0, 1.0)
START_RGBA = (1.0, 0.0, 0.0, 1.0)


def cell_centre(cell: int, width: int, height: int) -> tuple[float, float]:
    """Pixel (x, y) of a CliffWalking cell's centre in a ``width`` x ``height`` frame."""
    row, col = divmod(int(cell), CLIFF_COLS)
    return (col + 0.5) * width / CLIFF_COLS, (row + 0.5) * height / CLIFF_ROWS


def draw_cliff_path(frame: np.ndarray, cells: Sequence[int]) -> np.ndarray:
    """``frame`` (uint8 ``[H, W, 3]``) with the path through ``cells`` drawn on it (a new array).

    A line joins the cells' centres, with a dot on each but the last (the agent stands there).
    """
    height, width = frame.shape[:2]
    radius = max(min(width / CLIFF_COLS, height / CLIFF_ROWS) * 0.12, 1.5)
    points = [cell_centre(cell, width, height) for cell in cells]
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    if len(points) > 1:
        draw.line(points, fill=PATH_COLOUR, width=max(round(radius * 0.8), 1))
    for x, y in points[:-1]:
        draw.ellipse((x - radius, y - radius, x + radius, y + radius), fill=PATH_COLOUR)
    return np.asarray(image)


def draw_cliff_paths(frames: np.ndarray, cells: Sequence[int]) -> np.ndarray:
    """Frame ``k`` with the path through ``cells[0..k]`` drawn on it.

    Args:
        frames: uint8 ``[N, H, W, 3]``, frame ``k`` showing the agent on ``cells[k]``.
        cells: the N cells, in order.

    Returns:
        A new uint8 ``[N, H, W, 3]`` array.
    """
    if len(frames) != len(cells):
        raise ValueError(f"{len(frames)} frames for {len(cells)} cells")
    return np.stack([draw_cliff_path(frame, cells[: k + 1]) for k, frame in enumerate(frames)])


def add_ground_cues(
    scene: object, *, start_xy: tuple[float, float], span: tuple[float, float]
) -> None:
    """Add the ruler lines and the start post to a MuJoCo scene (after ``update_scene``).

    Args:
        scene: a ``mujoco.MjvScene``.
        start_xy: where the body stood at the fragment's first state.
        span: the body's lowest and highest x over the fragment.
    """
    low = np.floor((span[0] - RULER_MARGIN) / RULER_EVERY) * RULER_EVERY
    high = np.ceil((span[1] + RULER_MARGIN) / RULER_EVERY) * RULER_EVERY
    for x in np.arange(low, high + RULER_EVERY / 2, RULER_EVERY):
        major = round(x / RULER_EVERY) % 5 == 0
        rgba = RULER_MAJOR_RGBA if major else RULER_RGBA
        _box(scene, (x, start_xy[1], 0.002), (0.04 if major else 0.015, 3.0, 0.002), rgba)
    _box(scene, (start_xy[0], start_xy[1], 0.5), (0.04, 0.04, 0.5), START_RGBA)


def _box(
    scene: object,
    pos: tuple[float, float, float],
    half_size: tuple[float, float, float],
    rgba: tuple[float, float, float, float],
) -> None:
    import mujoco

    if scene.ngeom >= scene.maxgeom:  # type: ignore[attr-defined]
        return  # a full scene keeps the body; the cues are extras
    geom = scene.geoms[scene.ngeom]  # type: ignore[attr-defined]
    mujoco.mjv_initGeom(
        geom,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=np.asarray(half_size, dtype=np.float64),
        pos=np.asarray(pos, dtype=np.float64),
        mat=np.eye(3).ravel(),
        rgba=np.asarray(rgba, dtype=np.float32),
    )
    geom.emission = 0.7  # the cue's own colour, whatever the light
    scene.ngeom += 1  # type: ignore[attr-defined]
