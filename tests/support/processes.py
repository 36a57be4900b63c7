"""Waiting for and stopping the real subprocesses that tests start."""

from __future__ import annotations

import subprocess
import time

import httpx


def wait_until_answering(
    process: subprocess.Popen[bytes], url: str, *, name: str, timeout: float
) -> None:
    """Poll ``url`` until it answers 200; raise if ``process`` dies or ``timeout`` passes."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"{name} exited with {process.returncode}")
        try:
            if httpx.get(url, timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.05)
    stop_process(process)
    raise RuntimeError(f"{name} did not answer on {url} within {timeout} s")


def stop_process(process: subprocess.Popen[bytes]) -> None:
    """SIGTERM and wait; SIGKILL after 10 s."""
    process.terminate()
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
