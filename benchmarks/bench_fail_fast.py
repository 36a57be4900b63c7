"""How fast bad input ends a command, and how fast Ctrl-C ends `leopard up`, as real processes.

Each bad-input case runs ``--repeats`` times next to the baseline ``leopard trainer --help``
(the same interpreter start and argparse, no work): the ratio of the median wall times says how
much a refusal costs beyond starting Python. The Ctrl-C case starts ``leopard up --oracle`` on
CliffWalking, sends SIGINT in reward training and in agent training, and reports the seconds
until every process is gone next to the time `leopard up` took to start (its own baseline).

Usage: ``python benchmarks/bench_fail_fast.py [--repeats 3] [--no-stop]`` (note the load:
``uptime``).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from server.client import LeopardAPIError, LeopardClient, ServerUnavailable  # noqa: E402

LEOPARD = [sys.executable, "-m", "leopard.cli"]
ENV = "leopard/CliffWalking-v0"


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def seconds(argv: list[str]) -> float:
    started = time.perf_counter()
    subprocess.run(argv, capture_output=True, check=False, timeout=120, cwd=ROOT)
    return time.perf_counter() - started


def bad_inputs(data_dir: Path) -> dict[str, list[str]]:
    nobody = f"http://127.0.0.1:{free_port()}"
    trainer = [*LEOPARD, "trainer", "--server", nobody, "--token", "t", "--data-dir", str(data_dir)]
    up = [*LEOPARD, "up", "--data-dir", str(data_dir), "--port", str(free_port())]
    return {
        "trainer, budget too small (CliffWalking)": [
            *trainer, "--env", ENV, "--rollout-steps", "9"
        ],
        "trainer, budget too small (HalfCheetah)": [
            *trainer, "--env", "leopard/HalfCheetah-v4", "--rollout-steps", "9"
        ],
        "trainer, server never reached (1 s)": [
            *trainer, "--env", ENV, "--wait-server-seconds", "1"
        ],
        "up, unknown database dialect": [*up, "--db", "nosuchdialect://x/y"],
        "up, PostgreSQL refusing": [*up, "--db", f"postgresql+psycopg://u@127.0.0.1:{free_port()}/d"],
        "up, unknown env": [*up, "--ui-port", str(free_port()), "--env", "leopard/Nope-v0"],
    }  # fmt: skip


def phase(url: str, token: str) -> str | None:
    try:
        runs = LeopardClient(url, token).list_runs(ENV)
    except (LeopardAPIError, ServerUnavailable):
        return None
    return runs[0].phase if runs else None


def stop_time(data_dir: Path, wanted: str) -> tuple[float, float]:
    """(seconds from start to `wanted`, seconds from SIGINT to every process gone)."""
    port = free_port()
    argv = [*LEOPARD, "up", "--oracle", "--data-dir", str(data_dir), "--port", str(port)]
    argv += ["--ui-port", str(free_port()), "--iterations", "3", "--rollout-steps", "32000"]
    started = time.perf_counter()
    process = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    token_file = data_dir / "tokens.json"
    while not token_file.exists() or not token_file.read_text().strip().endswith("}"):
        time.sleep(0.1)  # `up` writes it once the database is migrated
    token = json.loads(token_file.read_text())["trainer"]
    while phase(f"http://127.0.0.1:{port}", token) != wanted:
        time.sleep(0.05)
    reached = time.perf_counter() - started
    children = [int(p.read_text()) for p in (data_dir / "pids").glob("*.pid")]
    sent = time.perf_counter()
    process.send_signal(signal.SIGINT)
    process.wait(timeout=60)
    while any(Path(f"/proc/{pid}").exists() for pid in children):
        time.sleep(0.01)
    return reached, time.perf_counter() - sent


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-stop", action="store_true", help="skip the Ctrl-C case")
    args = parser.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    print(f"load: {os.getloadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        baseline = statistics.median(
            seconds([*LEOPARD, "trainer", "--help"]) for _ in range(args.repeats)
        )
        print(f"baseline `leopard trainer --help`: {baseline:.2f} s")
        for name, argv in bad_inputs(root / "data").items():
            median = statistics.median(seconds(argv) for _ in range(args.repeats))
            print(f"{name}: {median:.2f} s = {median / baseline:.1f} x baseline")
        if not args.no_stop:
            for wanted in ("training_reward", "training_agent"):
                reached, stop = stop_time(root / f"up-{wanted}", wanted)
                print(
                    f"Ctrl-C in {wanted}: all gone {stop:.2f} s after SIGINT "
                    f"(start: {reached:.1f} s)"
                )
    print(f"load: {os.getloadavg()}")


if __name__ == "__main__":
    main()
