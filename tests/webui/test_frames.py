"""JPEG encoding and side-by-side composition of clips."""

from __future__ import annotations

import numpy as np
import pytest

from webui.frames import (
    GAP_COLOUR,
    decode_clip,
    decode_jpeg,
    encode_clip,
    encode_jpeg,
    side_by_side,
)


def solid(n: int, height: int, width: int, value: int) -> np.ndarray:
    return np.full((n, height, width, 3), value, dtype=np.uint8)


def test_side_by_side_places_each_clip_on_its_side_with_a_gap() -> None:
    out = side_by_side(solid(3, 8, 10, 40), solid(3, 8, 6, 200), gap=4)
    assert out.shape == (3, 8, 20, 3)
    assert np.all(out[:, :, :10] == 40)
    assert np.all(out[:, :, 10:14] == GAP_COLOUR)
    assert np.all(out[:, :, 14:] == 200)


def test_the_shorter_clip_holds_its_last_frame() -> None:
    left = np.stack([np.full((4, 4, 3), i, dtype=np.uint8) for i in range(5)])
    right = np.stack([np.full((4, 4, 3), 100 + i, dtype=np.uint8) for i in range(2)])
    out = side_by_side(left, right, gap=0)
    assert out.shape[0] == 5
    assert [int(f[0, 0, 0]) for f in out] == [0, 1, 2, 3, 4]
    assert [int(f[0, 4, 0]) for f in out] == [100, 101, 101, 101, 101]


def test_side_by_side_rejects_clips_of_different_heights_or_dtypes() -> None:
    with pytest.raises(ValueError, match="height"):
        side_by_side(solid(1, 8, 8, 0), solid(1, 9, 8, 0))
    with pytest.raises(ValueError, match="uint8"):
        side_by_side(solid(1, 8, 8, 0).astype(np.float32), solid(1, 8, 8, 0))
    with pytest.raises(ValueError, match="no frames"):
        side_by_side(solid(0, 8, 8, 0), solid(1, 8, 8, 0))


def test_jpeg_round_trip_keeps_the_picture() -> None:
    rng = np.random.default_rng(0)
    frame = np.zeros((48, 64, 3), dtype=np.uint8)
    frame[:, :32] = (250, 20, 20)  # a red half and a blue half: JPEG must keep them apart
    frame[:, 32:] = (20, 20, 250)
    frame += rng.integers(0, 3, frame.shape, dtype=np.uint8)
    data = encode_jpeg(frame, quality=90)
    assert data[:2] == b"\xff\xd8"  # JPEG start-of-image marker
    back = decode_jpeg(data)
    assert back.shape == frame.shape
    assert np.abs(back.astype(int) - frame.astype(int)).mean() < 4


def test_encode_clip_gives_one_jpeg_per_frame() -> None:
    clip = np.stack([np.full((16, 16, 3), 10 * i, dtype=np.uint8) for i in range(4)])
    jpegs = encode_clip(clip)
    assert len(jpegs) == 4
    means = decode_clip(jpegs).reshape(4, -1).mean(axis=1)
    assert np.allclose(means, [0, 10, 20, 30], atol=2)


def test_encode_jpeg_rejects_a_grey_frame() -> None:
    with pytest.raises(ValueError, match=r"\[H, W, 3\]"):
        encode_jpeg(np.zeros((8, 8), dtype=np.uint8))
