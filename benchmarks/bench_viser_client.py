"""Where viser's own page start-up goes, and what serving its client differently would save.

The UI's page load to the first pair is viser's client start-up plus about 0.1 s of the UI's
(`bench_ui_latency.py` times both). viser 1.1.1 ships its client as one HTML file: a 2.5 MB
script packed (base-88 text of zstd) inside it, which the browser unpacks with a WebAssembly
zstd and then compiles on every load, because an inline script is never code-cached.

This benchmark serves the same bare viser page (one caption and one picture on connect) two
ways, alternating, in one headless Debian chromium:

- **stock**: viser's own file;
- **unpacked**: the script, its CSS and the zstd WebAssembly unpacked here and served as
  files with ``Cache-Control: immutable``, so the browser skips the unpacking and, once it has
  seen the script, reuses the compiled code.

and times opening the page until the picture shows, in fresh browser contexts (a first visit)
and in one context (repeat visits, from its third load on, when Chromium uses its code cache).
Prints the medians and the ratio stock/unpacked. ``--profile`` also prints a sampled CPU
profile of one stock load by function. Run: ``python benchmarks/bench_viser_client.py
[--rounds 2] [--loads 6]``; say the machine's load (``uptime``) beside the figures.
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import gzip
import hashlib
import re
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import viser
import viser.infra._infra as viser_infra
import websockets.asyncio.server
import zstandard
from websockets.datastructures import Headers
from websockets.http11 import Response

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_ui_latency import show_one_pair_on_connect
from tests.support.server_process import free_port
from tests.webui.support import chromium

PICTURE_SHOWN = """() => document.querySelector("img[src^='blob:']")"""
ALPHABET = (
    "!#$%()*+,-./0123456789:;=?@ABCDEFGHIJKLMNOPQRSTUVWXYZ[\\]^_abcdefghijklmnopqrstuvwxyz{|}~"
)
DIGIT = {c: i for i, c in enumerate(ALPHABET)}
PACKED = re.compile(
    r'<script data-p="([^"]*)" data-ss="(\d+)" data-cs="(\d+)">(.*?)</script>', re.S
)


def base88(text: str) -> bytes:
    """viser's loader's text-to-bytes decoding (5 characters per 4 bytes)."""
    out = bytearray()
    for i in range(0, len(text), 5):
        chunk = text[i : i + 5]
        value = 0
        for character in chunk:
            value = value * 88 + DIGIT[character]
        out += value.to_bytes(4 if len(chunk) == 5 else len(chunk) - 1, "big")
    return bytes(out)


def unpacked_client() -> dict[str, tuple[bytes, str]]:
    """viser's single-file client as separate, content-addressed files: path -> (body, type)."""
    html = (Path(viser.__file__).parent / "client" / "build" / "index.html").read_text("utf-8")
    packed = PACKED.search(html)
    assert packed, "viser's client is no longer one packed file: this benchmark needs updating"
    payload, css_size, code_size, loader = packed.groups()
    both = zstandard.ZstdDecompressor().decompress(
        base88(payload), max_output_size=int(css_size) + int(code_size)
    )
    css, code = both[: int(css_size)], both[int(css_size) :]
    wasm_text = re.search(r'const gzWasm="([^"]*)"', loader)
    assert wasm_text
    wasm = gzip.decompress(base88(wasm_text.group(1).replace("\\\\", "\\")))
    name = "/_client/" + hashlib.sha256(both + wasm).hexdigest()[:16]
    # The app expects the loader to publish the compiled zstd module before it runs.
    page = (
        html[: packed.start()]
        + (
            f'<link rel="stylesheet" href="{name}.css"><link rel="modulepreload" href="{name}.js">'
            f'<script type="module">globalThis.__viserZstdWasm = await WebAssembly'
            f'.compileStreaming(fetch("{name}.wasm")); await import("{name}.js");</script>'
        )
        + html[packed.end() :]
    )
    return {
        "/": (page.encode(), "text/html; charset=utf-8"),
        f"{name}.js": (code, "application/javascript"),
        f"{name}.css": (css, "text/css"),
        f"{name}.wasm": (wasm, "application/wasm"),
    }


def serving(files: dict[str, tuple[bytes, str]], viser_handler: Callable[..., Any]) -> Any:
    """A websockets ``process_request`` that answers ``files`` and leaves the rest to viser."""
    gzipped = {path: gzip.compress(body, 6) for path, (body, _) in files.items()}

    def handler(connection: Any, request: Any) -> Any:
        path = request.path.partition("?")[0]
        if request.headers.get("Upgrade") == "websocket" or path not in files:
            return viser_handler(connection, request)
        cache = "no-cache" if path == "/" else "public, max-age=31536000, immutable"
        headers = {"Content-Type": files[path][1], "Content-Encoding": "gzip"}
        headers |= {"Content-Length": str(len(gzipped[path])), "Cache-Control": cache}
        return Response(200, "OK", Headers(headers), gzipped[path])

    return handler


@contextlib.contextmanager
def bare_page(files: dict[str, tuple[bytes, str]] | None) -> Iterator[str]:
    """A viser server showing one caption and a 960x240 picture on connect; its URL."""
    real_serve = websockets.asyncio.server.serve
    if files is not None:  # viser's server reads this module attribute as it starts
        ours = files

        def serve(*args: Any, process_request: Any = None, **kwargs: Any) -> Any:
            return real_serve(*args, process_request=serving(ours, process_request), **kwargs)

        viser_infra.websockets.asyncio.server.serve = serve  # type: ignore[assignment,misc]
    try:
        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    finally:
        viser_infra.websockets.asyncio.server.serve = real_serve  # type: ignore[misc]
    show_one_pair_on_connect(server)
    try:
        yield f"http://127.0.0.1:{server.get_port()}"
    finally:
        server.stop()


def load_times(url: str, browser: Any, *, loads: int, one_context: bool) -> list[float]:
    """Milliseconds from opening ``url`` until the picture shows, ``loads`` times."""
    shared = browser.new_context(viewport={"width": 1400, "height": 900}) if one_context else None
    times = []
    for _ in range(loads):
        context = shared or browser.new_context(viewport={"width": 1400, "height": 900})
        page = context.new_page()
        started = time.perf_counter()
        page.goto(url)
        page.wait_for_function(PICTURE_SHOWN, timeout=60_000, polling="raf")
        times.append(1000 * (time.perf_counter() - started))
        page.close()
        if context is not shared:
            context.close()
    if shared is not None:
        shared.close()
    return times


def profile_one_load(url: str, browser: Any, top: int = 12) -> None:
    """Print a sampled CPU profile of one page load: self time by function."""
    context = browser.new_context(viewport={"width": 1400, "height": 900})
    page = context.new_page()
    cdp = context.new_cdp_session(page)
    cdp.send("Profiler.enable")
    cdp.send("Profiler.setSamplingInterval", {"interval": 200})
    cdp.send("Profiler.start")
    page.goto(url)
    page.wait_for_function(PICTURE_SHOWN, timeout=60_000, polling="raf")
    profile = cdp.send("Profiler.stop")["profile"]
    context.close()
    frames = {node["id"]: node["callFrame"] for node in profile["nodes"]}
    self_ms: collections.Counter[str] = collections.Counter()
    for sample, delta in zip(profile["samples"][1:], profile["timeDeltas"][1:], strict=True):
        frame = frames[sample]
        where = f"{frame['url'][-24:]}:{frame['lineNumber']}:{frame['columnNumber']}"
        self_ms[f"{frame['functionName'] or '(anonymous)'} {where}"] += delta / 1000
    print(f"one stock load, {sum(self_ms.values()):.0f} ms sampled; self time by function:")
    for name, ms in self_ms.most_common(top):
        print(f"  {ms:7.1f} ms  {name}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=2, help="alternations of the two pages")
    parser.add_argument("--loads", type=int, default=6, help="loads per page per round and way")
    parser.add_argument("--profile", action="store_true", help="profile one stock load first")
    args = parser.parse_args()
    files = unpacked_client()
    times: dict[tuple[str, str], list[float]] = collections.defaultdict(list)
    with chromium() as browser, bare_page(None) as stock, bare_page(files) as unpacked:
        if args.profile:
            profile_one_load(stock, browser)
        for _ in range(args.rounds):
            for name, url in (("stock", stock), ("unpacked", unpacked)):
                times[name, "first visit"] += load_times(
                    url, browser, loads=args.loads, one_context=False
                )
                repeat = load_times(url, browser, loads=args.loads, one_context=True)
                times[name, "repeat visit"] += repeat[2:]
    for visit in ("first visit", "repeat visit"):
        stock_ms, unpacked_ms = (float(np.median(times[n, visit])) for n in ("stock", "unpacked"))
        n = len(times["stock", visit])
        print(
            f"{visit:12s}: stock p50 {stock_ms:6.0f} ms, unpacked p50 {unpacked_ms:6.0f} ms "
            f"(n={n} each); ratio stock/unpacked {stock_ms / unpacked_ms:.2f}"
        )


if __name__ == "__main__":
    main()
