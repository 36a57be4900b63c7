"""Atomic checkpoint directories: a crash at any instant leaves the latest complete one usable.

A checkpoint is a directory ``<root>/<seq:06d>-<label>/`` holding whatever files the daemon
writes plus ``manifest.json``. It is assembled in a hidden temporary directory, every file and
the directory itself are fsynced, and only then is it renamed into place (rename is atomic on
POSIX) and the parent fsynced. So a checkpoint either exists with every file or does not exist;
`CheckpointStore.latest` never sees a half-written one. Leftover temporary directories from a
killed process are deleted on the next start.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MANIFEST = "manifest.json"
_NAME = re.compile(r"^(\d{6})-([A-Za-z0-9_.-]+)$")
_TMP_PREFIX = ".tmp-"


@dataclass(frozen=True)
class Checkpoint:
    """One complete checkpoint on disk.

    Attributes:
        path: its directory.
        sequence: position in the order checkpoints were written (0, 1, ...).
        label: short tag given when it was written (e.g. ``it0003-agent``).
        meta: the JSON metadata stored in its manifest.
    """

    path: Path
    sequence: int
    label: str
    meta: dict[str, Any]


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(root: Path) -> None:
    # Files first, then their directories bottom-up, so every name and byte is durable.
    for directory, _dirs, files in os.walk(root, topdown=False):
        for name in files:
            _fsync_path(Path(directory) / name)
        _fsync_path(Path(directory))


class CheckpointStore:
    """The checkpoints of one run, in ``root``.

    Args:
        root: directory holding the checkpoints (created if missing).
        keep: how many of the newest complete checkpoints to keep; older ones are deleted.
    """

    def __init__(self, root: Path, *, keep: int = 2) -> None:
        if keep < 1:
            raise ValueError(f"keep must be >= 1 checkpoint, got {keep}")
        self.root = Path(root)
        self.keep = keep
        self.root.mkdir(parents=True, exist_ok=True)
        self._remove_leftovers()

    def _remove_leftovers(self) -> None:
        for path in self.root.glob(_TMP_PREFIX + "*"):
            shutil.rmtree(path, ignore_errors=True)

    def list(self) -> list[Checkpoint]:
        """Every complete checkpoint, oldest first."""
        found = []
        for path in self.root.iterdir():
            match = _NAME.match(path.name)
            if not match or not (path / MANIFEST).is_file():
                continue
            manifest = json.loads((path / MANIFEST).read_text())
            found.append(Checkpoint(path, int(match[1]), match[2], manifest["meta"]))
        return sorted(found, key=lambda checkpoint: checkpoint.sequence)

    def latest(self) -> Checkpoint | None:
        """The newest complete checkpoint, or None for a fresh run."""
        checkpoints = self.list()
        return checkpoints[-1] if checkpoints else None

    def save(self, label: str, meta: dict[str, Any], write: Callable[[Path], None]) -> Checkpoint:
        """Write a new checkpoint atomically.

        Args:
            label: short tag for the directory name (letters, digits, ``_.-``).
            meta: JSON-serialisable metadata kept in the manifest.
            write: called with an empty directory; writes the checkpoint's files into it.

        Returns:
            The checkpoint, once it is durable on disk.
        """
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", label):
            raise ValueError(f"checkpoint label {label!r} may only hold letters, digits and _.-")
        latest = self.latest()
        sequence = 0 if latest is None else latest.sequence + 1
        staging = Path(tempfile.mkdtemp(prefix=_TMP_PREFIX, dir=self.root))
        try:
            write(staging)
            # The manifest is written last: its presence marks the content as complete.
            (staging / MANIFEST).write_text(json.dumps({"meta": meta}, indent=1, sort_keys=True))
            _fsync_tree(staging)
            final = self.root / f"{sequence:06d}-{label}"
            os.rename(staging, final)
            _fsync_path(self.root)
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        self._prune()
        return Checkpoint(final, sequence, label, meta)

    def _prune(self) -> None:
        for old in self.list()[: -self.keep]:
            # Renamed out of the naming scheme first, so a kill mid-delete leaves no husk that
            # `list` would take for a complete checkpoint.
            doomed = self.root / f"{_TMP_PREFIX}old-{old.path.name}"
            os.rename(old.path, doomed)
            shutil.rmtree(doomed, ignore_errors=True)
