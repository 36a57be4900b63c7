"""The on-disk clip cache."""

from __future__ import annotations

from pathlib import Path

import pytest

from webui.render_cache import ClipKey, FrameCache


def key(**changes: object) -> ClipKey:
    fields: dict[str, object] = {
        "env": "leopard/CliffWalking-v0",
        "source": "trajectory",
        "item_id": "7",
        "start": 16,
        "length": 16,
        "width": 32,
        "height": 24,
    }
    fields.update(changes)
    return ClipKey(**fields)  # type: ignore[arg-type]


def test_put_then_get_returns_the_same_bytes(tmp_path: Path) -> None:
    cache = FrameCache(tmp_path)
    frames = [b"\xff\xd8first", b"", b"\xff\xd8third-frame"]
    cache.put(key(), frames)
    assert cache.get(key()) == frames
    # a second cache on the same directory (another process) sees it too
    assert FrameCache(tmp_path).get(key()) == frames


def test_keys_and_sizes_do_not_collide(tmp_path: Path) -> None:
    cache = FrameCache(tmp_path)
    cache.put(key(), [b"a"])
    assert cache.get(key(start=17)) is None
    assert cache.get(key(source="demonstration")) is None
    assert cache.get(key(env="leopard/HalfCheetah-v4")) is None
    assert cache.get(key(width=64, height=48)) is None


def test_a_corrupt_file_reads_as_missing(tmp_path: Path) -> None:
    cache = FrameCache(tmp_path)
    cache.path(key()).write_bytes(b"not an npz")
    assert cache.get(key()) is None
    cache.put(key(), [b"x"])  # and is replaced by the next render
    assert cache.get(key()) == [b"x"]
    assert not list(cache.directory.glob("*.tmp"))


def test_file_names_are_safe_for_env_names_with_slashes() -> None:
    name = key().file_name()
    assert "/" not in name
    assert name.endswith(".npz")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"start": -1}, "start"),
        ({"length": 0}, "length"),
        ({"source": "x"}, "source"),
        ({"item_id": ""}, "non-empty"),
        ({"width": 0}, "size"),
    ],
)
def test_bad_keys_are_rejected(changes: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        key(**changes)
