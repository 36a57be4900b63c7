"""The answer -> next pair wait of two checkouts of LEOPARD, side by side in one browser.

To see what a change to the web UI does to the wait after answering: the same measurement as
`bench_ui_latency.py` (its ``measure``: a fresh server, a queue of pending queries, a real
`leopard ui` with ``--ahead 3`` and Debian chromium clicking "Left is better"), run for the code
of ``--before`` and of ``--after`` in turn, alternating their order each round so that the
machine's load falls on both alike. Each run's server and UI processes import the code of their
checkout (``PYTHONPATH``). Prints p50/p95 of both, over all answers and without the first
``--skip`` of each run (the look-ahead may not have caught up yet), and the ratio before/after.
With ``--loads N``, each run first opens the page N times (a fresh page each, a queue waiting)
and times page load to the first playable pair, as `bench_ui_latency.py` does.

Run: ``MUJOCO_GL=egl python benchmarks/bench_ui_ab.py --before DIR [--after DIR]
[--env leopard/CliffWalking-v0] [--answers 25] [--think 1] [--rounds 2] [--loads 3]``, where
DIR is a checkout of the code to compare (e.g. ``git worktree add /tmp/before main``); say the
machine's load (``uptime``) beside the figures.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

from bench_ui_latency import measure  # noqa: E402  (after the path is set)

from tests.webui.support import chromium  # noqa: E402


def percentiles(waits: list[float]) -> str:
    p50, p95 = np.percentile(waits, [50, 95])
    return f"n={len(waits):3d} p50 {p50:6.1f} ms  p95 {p95:6.1f} ms"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--before", type=Path, required=True, help="checkout to compare with")
    parser.add_argument("--after", type=Path, default=HERE.parent, help="default: this one")
    parser.add_argument("--env", default="leopard/CliffWalking-v0")
    parser.add_argument("--answers", type=int, default=25, help="answers per run (<= 26)")
    parser.add_argument("--think", type=float, default=1.0, help="seconds before each answer")
    parser.add_argument("--rounds", type=int, default=2, help="runs of each checkout")
    parser.add_argument("--skip", type=int, default=3, help="first answers of a run left out")
    parser.add_argument("--loads", type=int, default=0, help="page loads timed per run")
    args = parser.parse_args()
    trees = {"before": args.before.resolve(), "after": args.after.resolve()}
    for name, tree in trees.items():
        if not (tree / "webui" / "app.py").is_file():
            parser.error(f"--{name} {tree} is not a LEOPARD checkout (no webui/app.py)")
    waits: dict[str, list[float]] = {name: [] for name in trees}
    settled: dict[str, list[float]] = {name: [] for name in trees}
    opened: dict[str, list[float]] = {name: [] for name in trees}
    with chromium() as browser:
        for round_index in range(args.rounds):
            order = list(trees.items())
            for name, tree in order if round_index % 2 == 0 else order[::-1]:
                os.environ["PYTHONPATH"] = str(tree)  # the server's and the UI's code
                run, loads = measure(
                    args.env,
                    ahead=3,
                    answers=args.answers,
                    think=args.think,
                    browser=browser,
                    loads=args.loads,
                )
                waits[name] += run.tolist()
                opened[name] += loads.tolist()
                settled[name] += run[args.skip :].tolist()
                load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
                p95 = np.percentile(run, 95)
                pages = " ".join(f"{t:.0f}" for t in loads)
                pages = f", page loads {pages} ms" if pages else ""
                print(f"round {round_index + 1} {name}: p95 {p95:.0f} ms{pages}, load {load}")
    print(f"{args.env}: {args.answers} answers a run, {args.think:.1f} s before each answer")
    for name in trees:
        print(
            f"{name:6s} all: {percentiles(waits[name])} | without the first {args.skip}: "
            f"{percentiles(settled[name])}"
        )
    before, after = (np.percentile(waits[name], 95) for name in trees)
    print(f"p95 ratio before/after: {before / after:.2f}")
    if args.loads:
        for name in trees:
            first = [opened[name][i] for i in range(0, len(opened[name]), args.loads)]
            print(
                f"{name:6s} page load to first pair: {percentiles(opened[name])}; "
                f"first load of each run (empty clip cache) p50 {np.percentile(first, 50):.0f} ms"
            )
        load_before, load_after = (np.percentile(opened[name], 50) for name in trees)
        print(f"page load p50 ratio before/after: {load_before / load_after:.2f}")


if __name__ == "__main__":
    main()
