"""An on-disk cache of encoded clips, one file per fragment and picture size.

A fragment is rendered and JPEG-encoded once; every later showing (another labeller, a restarted
UI, a query that reuses a fragment) reads the file back. Writes go through a temporary file and
``os.replace``, so several UI processes may share one cache directory.
"""

from __future__ import annotations

import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

Source = Literal["trajectory", "demonstration"]
_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")
# Bumped whenever the pictures change (e.g. cues drawn in), so older cached clips are not served.
PICTURE_VERSION = "cues1"


@dataclass(frozen=True)
class ClipKey:
    """Which frames a clip shows: ``length`` steps of a stored item from ``start``, at a size.

    The clip holds ``length + 1`` frames (the state before each step and the last one).
    """

    env: str
    source: Source
    item_id: str
    start: int
    length: int
    width: int
    height: int

    def __post_init__(self) -> None:
        if self.source not in ("trajectory", "demonstration"):
            raise ValueError(f"source must be 'trajectory' or 'demonstration', got {self.source}")
        if self.start < 0:
            raise ValueError(f"start must be >= 0, got {self.start}")
        if self.length < 1:
            raise ValueError(f"length must be >= 1, got {self.length}")
        if not self.env or not self.item_id:
            raise ValueError("env and item_id must be non-empty")
        if self.width < 1 or self.height < 1:
            raise ValueError(f"frame size must be positive, got {self.width}x{self.height}")

    def file_name(self) -> str:
        """A file name unique to this key, safe on every file system."""
        parts = (self.env, self.source, self.item_id, str(self.start), str(self.length))
        size = f"{self.width}x{self.height}"
        name = "-".join(_SAFE.sub("_", part) for part in (*parts, size))
        return f"{name}-{PICTURE_VERSION}.npz"


class FrameCache:
    """JPEG clips on disk, one file per `ClipKey`.

    Args:
        root: the cache directory (created if missing).
    """

    def __init__(self, root: Path) -> None:
        self.directory = Path(root)
        self.directory.mkdir(parents=True, exist_ok=True)

    def path(self, key: ClipKey) -> Path:
        return self.directory / key.file_name()

    def get(self, key: ClipKey) -> list[bytes] | None:
        """The cached JPEG frames of ``key``, or None when absent or unreadable."""
        try:
            with np.load(self.path(key), allow_pickle=False) as archive:
                offsets, data = archive["offsets"], archive["data"]
        except (OSError, KeyError, ValueError):
            return None
        blob = data.tobytes()
        return [blob[offsets[i] : offsets[i + 1]] for i in range(len(offsets) - 1)]

    def put(self, key: ClipKey, jpegs: list[bytes]) -> None:
        """Store the JPEG frames of ``key`` (replacing any earlier copy)."""
        if not jpegs:
            raise ValueError("a clip holds at least one frame")
        offsets = np.cumsum([0, *(len(frame) for frame in jpegs)], dtype=np.int64)
        data = np.frombuffer(b"".join(jpegs), dtype=np.uint8)
        handle, temporary = tempfile.mkstemp(dir=self.directory, suffix=".tmp")
        try:
            with os.fdopen(handle, "wb") as file:
                np.savez(file, offsets=offsets, data=data)
            os.replace(temporary, self.path(key))
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
