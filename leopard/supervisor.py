"""Run several child processes as one: prefixed logs, restarts after crashes, clean shutdown.

`leopard up` uses this to keep the server, the trainer daemon, the web UI and the oracle alive
together. Each child runs in its own session so a Ctrl-C reaches only this supervisor, which then
stops the children in reverse start order (the server last, so the others can finish talking to
it).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import IO

STOP_TIMEOUT_S = 15.0


@dataclass(frozen=True)
class ProcessSpec:
    """One child process.

    Attributes:
        name: short name used as the log prefix.
        argv: the command line.
        restart: restart it when it dies by a signal or with a non-zero exit code.
        env: extra environment variables.
        ready: polled after start until it returns True (or the process dies), before the next
            process starts, so that clients start after their server answers.
    """

    name: str
    argv: Sequence[str]
    restart: bool = False
    env: dict[str, str] = field(default_factory=dict)
    ready: Callable[[], bool] | None = None

    def __post_init__(self) -> None:
        if not self.name or not self.argv:
            raise ValueError("a process needs a name and a command line")


@dataclass
class _Child:
    spec: ProcessSpec
    process: subprocess.Popen[bytes]
    restarts: int = 0


class Supervisor:
    """Starts, watches and stops a group of processes.

    Args:
        specs: processes in start order.
        out: where prefixed log lines go.
        max_restarts: restarts allowed per process before the supervisor gives up on it.
        on_start: called with (name, pid) every time a process (re)starts.
    """

    def __init__(
        self,
        specs: Sequence[ProcessSpec],
        *,
        out: IO[str] = sys.stdout,
        max_restarts: int = 5,
        on_start: Callable[[str, int], None] | None = None,
    ) -> None:
        self.specs = list(specs)
        self.out = out
        self.max_restarts = max_restarts
        self.on_start = on_start
        self.children: dict[str, _Child] = {}
        self._stopping = threading.Event()
        self._lock = threading.Lock()

    def log(self, name: str, line: str) -> None:
        with self._lock:
            self.out.write(f"[{name:>7}] {line.rstrip()}\n")
            self.out.flush()

    def start(self, spec: ProcessSpec) -> _Child:
        process = subprocess.Popen(
            list(spec.argv),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1", **spec.env},
            start_new_session=True,
        )
        threading.Thread(target=self._pump, args=(spec.name, process), daemon=True).start()
        self.log("up", f"started {spec.name} (pid {process.pid})")
        if self.on_start is not None:
            self.on_start(spec.name, process.pid)
        return _Child(spec, process)

    def _pump(self, name: str, process: subprocess.Popen[bytes]) -> None:
        assert process.stdout is not None
        for raw in process.stdout:
            self.log(name, raw.decode(errors="replace"))

    def run(self, *, until_exit_of: str | None = None) -> int:
        """Start everything and watch it until stopped (or until one named process exits 0).

        Returns:
            0 after a clean stop, 1 when a process kept crashing.
        """
        for spec in self.specs:
            self.children[spec.name] = self.start(spec)
            self._wait_ready(self.children[spec.name])
        stop_signals = (signal.SIGINT, signal.SIGTERM)
        previous = {sig: signal.signal(sig, self._request_stop) for sig in stop_signals}
        try:
            return self._watch(until_exit_of)
        finally:
            self.stop()
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _wait_ready(self, child: _Child, timeout: float = 120.0) -> None:
        if child.spec.ready is None:
            return
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and child.process.poll() is None:
            if child.spec.ready():
                return
            time.sleep(0.2)
        self.log("up", f"{child.spec.name} is not ready; starting the rest anyway")

    def _request_stop(self, signum: int, _frame: object) -> None:
        self.log("up", f"received {signal.Signals(signum).name}; stopping everything")
        self._stopping.set()

    def _watch(self, until_exit_of: str | None) -> int:
        while not self._stopping.wait(0.5):
            for name, child in list(self.children.items()):
                code = child.process.poll()
                if code is None:
                    continue
                if code == 0 and name == until_exit_of:
                    self.log("up", f"{name} finished")
                    return 0
                if not child.spec.restart or code == 0:
                    if code != 0:
                        self.log("up", f"{name} exited with code {code}")
                        return 1
                    continue
                if child.restarts >= self.max_restarts:
                    self.log("up", f"{name} crashed {child.restarts + 1} times; giving up")
                    return 1
                self.log("up", f"{name} died (code {code}); restarting")
                time.sleep(min(2.0**child.restarts, 10.0))
                restarted = self.start(child.spec)
                restarted.restarts = child.restarts + 1
                self.children[name] = restarted
        return 0

    def stop(self) -> None:
        """SIGTERM every child in reverse start order, SIGKILL what outlives the timeout."""
        for spec in reversed(self.specs):
            child = self.children.get(spec.name)
            if child is None or child.process.poll() is not None:
                continue
            self._signal_group(child.process, signal.SIGTERM)
            try:
                child.process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                self.log("up", f"{spec.name} did not stop in {STOP_TIMEOUT_S:.0f} s; killing it")
                self._signal_group(child.process, signal.SIGKILL)
                child.process.wait()
            self.log("up", f"stopped {spec.name}")

    @staticmethod
    def _signal_group(process: subprocess.Popen[bytes], sig: signal.Signals) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, sig)
