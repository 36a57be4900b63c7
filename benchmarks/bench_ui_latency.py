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
and their ratio (goal: p95 <= 150 ms).

Page load to the first playable pair, with a queue waiting (goal <= 1 s): the shipped UI's page
is opened ``--loads`` times (a fresh page each time, Python's clock from ``goto`` until a pair's
caption and picture show), the first with an empty clip cache, the rest after it (the pair is
cached on disk then, as for any labeller who opens the page after the look-ahead rendered it).
The floor under that figure is viser's own page: ``--loads`` also times, in the same browser, a
bare viser server that shows one caption and one picture as soon as the browser connects (no
sign-in, no server, no rendering). Whatever the UI's page takes beyond it is the UI's.
Run: ``MUJOCO_GL=egl python benchmarks/bench_ui_latency.py [--answers 20] [--think 2.0]
[--loads 5]``; say the machine's load (``uptime``) beside the figures.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import viser

# The test helpers that start real processes live in the repository, not the installed package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.support.server_process import free_port, running_server, temporary_database
from tests.webui.support import chromium, make_queries, register_env, running_ui
from webui.frames import encode_jpeg
from webui.viser_compat import show_jpeg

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


FIRST_PAIR = """
() => document.querySelector('[data-query]') && document.querySelector("img[src^='blob:']")
"""


def page_loads(url: str, *, loads: int, browser: Any) -> np.ndarray:
    """Milliseconds from opening the page to the first pair playing, for ``loads`` fresh pages."""
    times = []
    for _ in range(loads):
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        started = time.perf_counter()
        page.goto(url)
        page.wait_for_function(FIRST_PAIR, timeout=120_000, polling="raf")
        times.append(1000 * (time.perf_counter() - started))
        page.close()
    return np.asarray(times)


def show_one_pair_on_connect(server: viser.ViserServer) -> None:
    """Make ``server`` a bare page: one caption and one 960x240 picture for each browser."""
    picture = encode_jpeg(np.full((240, 960, 3), 128, dtype=np.uint8))

    @server.on_client_connect
    def _show(client: viser.ClientHandle) -> None:
        client.gui.add_html('<div data-query="1">a pair</div>')
        show_jpeg(client.gui.add_image(np.zeros((8, 8, 3), np.uint8), format="jpeg"), picture)


def bare_viser_loads(*, loads: int, browser: Any) -> np.ndarray:
    """`page_loads` of a bare viser page: one caption and one 960x240 picture on connect."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    show_one_pair_on_connect(server)
    try:
        return page_loads(f"http://127.0.0.1:{server.get_port()}", loads=loads, browser=browser)
    finally:
        server.stop()


def measure(
    env: str, *, ahead: int, answers: int, think: float, browser: Any, loads: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Milliseconds from each click to the next pair showing, for a UI with ``ahead``; and
    from opening the page to the first pair, ``loads`` times (before any answer)."""
    with tempfile.TemporaryDirectory() as directory:
        root = Path(directory)
        with temporary_database(root) as url, running_server(url) as server:
            register_env(server.client("admin"), env)
            make_queries(server.client("trainer"), env, answers + 2)
            token = server.tokens["labeller"]
            with running_ui(server.url, root / "cache", token=token, ahead=ahead) as ui:
                opened = page_loads(ui.url, loads=loads, browser=browser)
                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                page.goto(ui.url)
                page.get_by_role("button", name=LEFT).wait_for(timeout=120_000)
                waits = []
                for _ in range(answers):
                    time.sleep(think)
                    waits.append(page.evaluate(MEASURE, LEFT))
                page.close()
    return np.asarray(waits), opened


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="leopard/HalfCheetah-v4")
    parser.add_argument("--answers", type=int, default=20)
    parser.add_argument("--think", type=float, default=2.0, help="seconds before each answer")
    parser.add_argument("--loads", type=int, default=5, help="page loads to time (shipped UI)")
    args = parser.parse_args()
    runs, opened, bare = {}, np.zeros(0), np.zeros(0)
    with chromium() as browser:
        if args.loads:
            bare = bare_viser_loads(loads=args.loads, browser=browser)
        for name, ahead in (("baseline (render when leased)", 0), ("ui (render ahead)", 3)):
            loads = args.loads if ahead else 0
            runs[name], times = measure(
                args.env,
                ahead=ahead,
                answers=args.answers,
                think=args.think,
                browser=browser,
                loads=loads,
            )
            opened = times if loads else opened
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
    if len(opened):
        warm = opened[1:] if len(opened) > 1 else opened
        print(
            f"page load to first pair: first (empty cache) {opened[0]:.0f} ms; later loads "
            f"p50 {np.percentile(warm, 50):.0f} ms, p95 {np.percentile(warm, 95):.0f} ms "
            f"(goal <= 1000 ms); ratio first/later p50 {opened[0] / np.percentile(warm, 50):.1f}"
        )
        floor = np.percentile(bare, 50)
        print(
            f"bare viser page (one picture on connect, same browser): p50 {floor:.0f} ms; "
            f"ratio UI later loads p50 / bare p50 {np.percentile(warm, 50) / floor:.2f}"
        )


if __name__ == "__main__":
    main()
