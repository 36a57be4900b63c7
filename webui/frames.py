"""Frame encoding: JPEG bytes per frame, and two clips composed side by side into one.

Both clips of a query travel to the browser as ONE image per tick, so they can never drift out of
sync: the left fragment on the left, the right one on the right, with a gap between them.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
from PIL import Image

GAP_PIXELS = 12
GAP_COLOUR = 255  # white, the page's background, so the two clips read as two pictures


def _check_frames(name: str, frames: np.ndarray) -> None:
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"{name} must be uint8 [N, H, W, 3], got {frames.dtype} {frames.shape}")
    if frames.shape[0] == 0:
        raise ValueError(f"{name} holds no frames")


def encode_jpeg(frame: np.ndarray, *, quality: int = 85) -> bytes:
    """Encode one RGB frame.

    Args:
        frame: uint8 ``[H, W, 3]``.
        quality: JPEG quality, 1 (worst) to 95.
    """
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[-1] != 3:
        raise ValueError(f"a frame must be uint8 [H, W, 3], got {frame.dtype} {frame.shape}")
    buffer = io.BytesIO()
    Image.fromarray(frame).save(buffer, format="JPEG", quality=quality)
    return buffer.getvalue()


def decode_jpeg(data: bytes) -> np.ndarray:
    """Decode JPEG bytes to uint8 ``[H, W, 3]``."""
    with Image.open(io.BytesIO(data)) as image:
        return np.asarray(image.convert("RGB"))


def encode_clip(frames: np.ndarray, *, quality: int = 85) -> list[bytes]:
    """Encode every frame of ``frames`` (uint8 ``[N, H, W, 3]``) to JPEG."""
    _check_frames("frames", frames)
    return [encode_jpeg(frame, quality=quality) for frame in frames]


def decode_clip(jpegs: Sequence[bytes]) -> np.ndarray:
    """Decode JPEG frames back to uint8 ``[N, H, W, 3]``."""
    if not jpegs:
        raise ValueError("a clip holds at least one frame")
    return np.stack([decode_jpeg(data) for data in jpegs])


def side_by_side(left: np.ndarray, right: np.ndarray, *, gap: int = GAP_PIXELS) -> np.ndarray:
    """Compose two clips into one, frame by frame.

    The shorter clip holds its last frame, so both loop together.

    Args:
        left: uint8 ``[N, H, W1, 3]``.
        right: uint8 ``[M, H, W2, 3]`` (same height as ``left``).
        gap: pixels of background between the clips.

    Returns:
        uint8 ``[max(N, M), H, W1 + gap + W2, 3]``.
    """
    _check_frames("left", left)
    _check_frames("right", right)
    if left.shape[1] != right.shape[1]:
        raise ValueError(f"clips differ in height: {left.shape[1]} vs {right.shape[1]}")
    n_frames = max(left.shape[0], right.shape[0])
    height = left.shape[1]
    out = np.full(
        (n_frames, height, left.shape[2] + gap + right.shape[2], 3), GAP_COLOUR, dtype=np.uint8
    )
    rows = np.arange(n_frames)
    out[:, :, : left.shape[2]] = left[np.minimum(rows, left.shape[0] - 1)]
    out[:, :, left.shape[2] + gap :] = right[np.minimum(rows, right.shape[0] - 1)]
    return out


MAX_CLIP_WIDTH = 474  # two clips and the gap fit the page's 960-pixel panel at natural size
_ASPECT = {"CliffWalking": 3.0, "LunarLander": 1.5}  # width / height of the env's own picture


def clip_size(gym_id: str, *, height: int = 240) -> tuple[int, int]:
    """(width, height) in pixels to render one clip of ``gym_id`` at, keeping its aspect ratio.

    MuJoCo and unknown envs get 4:3 (``mujoco.Renderer``'s default 320x240 at ``height=240``).
    """
    if height < 16:
        raise ValueError(f"clips must be at least 16 pixels high, got {height}")
    aspect = next((a for family, a in _ASPECT.items() if family in gym_id), 4 / 3)
    width = min(round(height * aspect), MAX_CLIP_WIDTH)
    return width, min(height, round(width / aspect))
