"""One trainer per run directory: an exclusive ``flock`` on ``<run dir>/trainer.lock``.

Two trainers on one run would interleave checkpoints and send different work under the same
idempotency keys. The kernel drops the lock when its holder exits however it exits (SIGKILL
included), so a stale lock file never blocks a restart; the file records the holder's pid for
the message.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import IO

from trainer.daemon.preflight import StartupError

LOCK_FILE = "trainer.lock"


def lock_run_directory(run_dir: Path, run: str) -> IO[str]:
    """Lock ``run_dir`` for this process (keep the returned file open as long as it runs).

    Raises:
        StartupError: another live process holds the lock.
    """
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        handle = (run_dir / LOCK_FILE).open("a+")
    except OSError as error:
        raise StartupError(
            f"cannot write the run directory {run_dir} ({error.strerror}); "
            "pass a --data-dir this process can write in"
        ) from None
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        handle.seek(0)
        holder = handle.read().strip() or "unknown"
        handle.close()
        raise StartupError(
            f"run '{run}' in {run_dir} is being trained by another trainer (pid {holder}); "
            "stop that one first or pick another --run"
        ) from None
    handle.seek(0)
    handle.truncate()
    handle.write(f"{os.getpid()}\n")
    handle.flush()
    return handle
