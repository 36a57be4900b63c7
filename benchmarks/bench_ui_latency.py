"""Wait after answering until the next pair is on screen, measured in the browser.

A real `leopard server`, a queue of pending HalfCheetah queries, and a real `leopard ui` driven by
headless Debian chromium. For each answer the page clicks "Left is better" and times, with
``performance.now()``, until the next query's clip is showing (the ``data-query`` caption and the
picture have both changed). The labeller "thinks" for ``--think`` seconds before each answer:
2 s by default, about one viewing of a 33-frame clip at 20 frames/s (people take longer; the
server's labeller statistics report the median).

Two UIs run in the same command, one after the other, each on its own fresh server and empty
clip cache: the baseline renders each pair when it is leased (``--ahead 0``), the UI as shipped
looks ahead and renders the next pairs in the background (``--ahead 3``). Prints p50/p95 of both
and their ratio (goal: p95 <= 150 ms). Run:
``MUJOCO_GL=egl python benchmarks/bench_ui_latency.py [--answers 20] [--think 2.0]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

# The test helpers that start real processes live in the repository, not the installed package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.support.server_process import running_server, temporary_database
from tests.webui.support import chromium, make_queries, register_env, running_ui

LEFT = "Left is better [1]"
# Click, then wait (per animation frame) until another query's caption and picture are showing.
MEASURE = """
async (label) => {
  const query = () => document.querySelector('[data-query]')?.dataset.query;
  const picture = () => document.querySelector("img[src^='blob:']")?.src;
  const button = [...document.querySelectorAll('button')].find(b => b.innerText.includes(label));
  const before = [query(), picture()];
  const started = performance.now();
  button.click();
  while (query() === before[0] || picture() === before[1] || !picture()) {
    await new Promise(resolve => requestAnimationFrame(resolve));
  }
  return performance.now() - started;
}
"""


def measure(env: str, *, ahead: int, answers: int, think: float, browser: Any) -> np.ndarray:
    """Milliseconds from each click to the next pair showing, for a UI with ``ahead``."""
    with tempfile.TemporaryDirectory() as directory:
        root = Path(directory)
        with temporary_database(root) as url, running_server(url) as server:
            register_env(server.client("admin"), env)
            make_queries(server.client("trainer"), env, answers + 2)
            token = server.tokens["labeller"]
            with running_ui(server.url, root / "cache", token=token, ahead=ahead) as ui:
                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                page.goto(ui.url)
                page.get_by_role("button", name=LEFT).wait_for(timeout=120_000)
                waits = []
                for _ in range(answers):
                    time.sleep(think)
                    waits.append(page.evaluate(MEASURE, LEFT))
                page.close()
    return np.asarray(waits)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="leopard/HalfCheetah-v4")
    parser.add_argument("--answers", type=int, default=20)
    parser.add_argument("--think", type=float, default=2.0, help="seconds before each answer")
    args = parser.parse_args()
    with chromium() as browser:
        runs = {
            name: measure(
                args.env, ahead=ahead, answers=args.answers, think=args.think, browser=browser
            )
            for name, ahead in (("baseline (render when leased)", 0), ("ui (render ahead)", 3))
        }
    print(f"{args.env}: {args.answers} answers each, {args.think:.1f} s before each answer")
    p95 = {}
    for name, waits in runs.items():
        p95[name] = float(np.percentile(waits, 95))
        print(
            f"{name:32s} p50 {np.percentile(waits, 50):7.1f} ms  p95 {p95[name]:7.1f} ms  "
            f"max {waits.max():7.1f} ms"
        )
    baseline, ui = p95.values()
    print(f"p95 ratio baseline/ui: {baseline / ui:.1f}; ui p95 {ui:.1f} ms (goal <= 150 ms)")


if __name__ == "__main__":
    main()
