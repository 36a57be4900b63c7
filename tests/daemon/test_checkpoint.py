"""Atomic checkpoints: complete or absent, even when the writer is SIGKILLed mid-write."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from trainer.daemon.checkpoint import CheckpointStore

# Writes checkpoints forever; each holds 3 files whose content all equal its sequence number.
WRITER = """
import sys
from pathlib import Path
from trainer.daemon.checkpoint import CheckpointStore

store = CheckpointStore(Path(sys.argv[1]), keep=2)
n = 0
while True:
    def write(directory, n=n):
        for name in ("a", "b", "c"):
            (directory / name).write_text(str(n) * 200_000)
    store.save(f"it{n}", {"n": n}, write)
    print(n, flush=True)
    n += 1
"""


def write_files(**files: str) -> Callable[[Path], None]:
    def write(directory: Path) -> None:
        for name, text in files.items():
            (directory / name).write_text(text)

    return write


def test_save_then_latest_returns_files_and_meta(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    assert store.latest() is None
    store.save("it1", {"iteration": 1}, write_files(model="one"))
    store.save("it2", {"iteration": 2}, write_files(model="two"))
    latest = store.latest()
    assert latest is not None
    assert (latest.sequence, latest.label, latest.meta) == (1, "it2", {"iteration": 2})
    assert (latest.path / "model").read_text() == "two"


def test_old_checkpoints_are_pruned(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path, keep=2)
    for i in range(5):
        store.save(f"it{i}", {"i": i}, write_files(x=str(i)))
    assert [c.meta["i"] for c in store.list()] == [3, 4]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000003-it3", "000004-it4"]


def test_a_failing_writer_leaves_nothing_behind(tmp_path: Path) -> None:
    store = CheckpointStore(tmp_path)
    store.save("good", {}, write_files(x="1"))

    def broken(directory: Path) -> None:
        (directory / "half").write_text("partial")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        store.save("bad", {}, broken)
    assert [c.label for c in store.list()] == ["good"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000000-good"]


def test_leftover_staging_directories_are_removed_on_open(tmp_path: Path) -> None:
    (tmp_path / ".tmp-abc").mkdir()
    (tmp_path / ".tmp-abc" / "junk").write_text("x")
    CheckpointStore(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_bad_labels_are_rejected(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="label"):
        CheckpointStore(tmp_path).save("it 1/x", {}, write_files())


def test_sigkill_mid_write_leaves_the_latest_checkpoint_complete(tmp_path: Path) -> None:
    for delay in (0.3, 0.55, 0.8):
        root = tmp_path / f"run{delay}"
        writer = subprocess.Popen(
            [sys.executable, "-c", WRITER, str(root)], stdout=subprocess.PIPE, text=True
        )
        assert writer.stdout is not None
        writer.stdout.readline()  # at least one checkpoint is complete
        time.sleep(delay)
        os.kill(writer.pid, signal.SIGKILL)
        writer.wait()
        store = CheckpointStore(root)
        latest = store.latest()
        assert latest is not None
        n = latest.meta["n"]
        for name in ("a", "b", "c"):
            assert (latest.path / name).read_text() == str(n) * 200_000
        assert json.loads((latest.path / "manifest.json").read_text())["meta"] == {"n": n}
        assert not [p for p in root.iterdir() if p.name.startswith(".tmp-")]
