"""`webui.viser_compat` against the installed viser: the private names it uses still exist and
still do what the UI needs, and no other web UI module reaches into viser's private parts."""

from __future__ import annotations

import ast
import io
import threading
import typing
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import viser
from PIL import Image

from tests.support.server_process import free_port
from tests.webui.support import chromium
from webui import demos_view, labelling
from webui.viser_compat import EarlyStorageReads, HotkeyKey, LiteralColor, show_jpeg

WEBUI = Path(labelling.__file__).parent
ADAPTER = WEBUI / "viser_compat.py"


def test_viser_still_accepts_the_hotkeys_and_colours_the_ui_uses() -> None:
    hotkeys = set(typing.get_args(HotkeyKey))
    colours = set(typing.get_args(LiteralColor))
    assert {key for _, _, key, _ in labelling.ANSWERS} | {labelling.PLAY_KEY} <= hotkeys
    assert {colour for _, _, _, colour in labelling.ANSWERS} <= colours
    assert set(demos_view.UPLOAD_COLOURS.values()) <= colours


def _private_names(path: Path) -> list[str]:
    """Private names a module reaches: imports of private modules, and private attributes of
    anything but ``self``, ``cls`` and modules other than viser (``argparse._SubParsersAction``
    is not viser's)."""
    tree = ast.parse(path.read_text())
    other_modules = {
        alias.asname or alias.name.split(".")[0]
        for node in ast.walk(tree)
        if isinstance(node, ast.Import)
        for alias in node.names
        if alias.name.split(".")[0] != "viser"
    }
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            modules = [node.module]
        elif isinstance(node, ast.Import):
            modules = [alias.name for alias in node.names]
        else:
            modules = []
        found += [m for m in modules if any(_private(part) for part in m.split("."))]
        if isinstance(node, ast.Attribute) and _private(node.attr):
            owner = node.value
            if not (isinstance(owner, ast.Name) and owner.id in {"self", "cls", *other_modules}):
                found.append(f"{ast.unparse(owner)}.{node.attr}")
    return found


def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def test_only_the_adapter_uses_private_names_of_viser() -> None:
    assert sorted(_private_names(ADAPTER)) == [
        "client._viser_server",  # peer_of: the raw websocket of a client
        "client._viser_server._websock_server",
        "client._viser_server._websock_server._live_connections",
        "image._data",
        "server._websock_server",  # EarlyStorageReads: callbacks when a websocket opens
        "viser._messages",
    ]
    others = {p.name: _private_names(p) for p in sorted(WEBUI.glob("*.py")) if p != ADAPTER}
    assert {name: found for name, found in others.items() if found} == {}


def _jpeg(width: int, height: int, rgb: tuple[int, int, int]) -> bytes:
    buffer = io.BytesIO()
    Image.new("RGB", (width, height), rgb).save(buffer, format="JPEG", quality=95)
    return buffer.getvalue()


@pytest.fixture
def image_on_a_page() -> Iterator[tuple[viser.GuiImageHandle, object]]:
    """A viser server showing one white 140 x 64 JPEG image to a headless browser."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    images: list[viser.GuiImageHandle] = []
    connected = threading.Event()

    @server.on_client_connect
    def _add_image(client: viser.ClientHandle) -> None:
        white = np.full((64, 140, 3), 255, dtype=np.uint8)
        images.append(client.gui.add_image(white, format="jpeg"))
        connected.set()

    try:
        with chromium() as browser:
            page = browser.new_page()
            page.goto(f"http://127.0.0.1:{server.get_port()}")
            assert connected.wait(timeout=60)
            page.wait_for_function(_IMAGE_SHOWN, arg=[140, 64], timeout=60_000)
            yield images[0], page
    finally:
        server.stop()


# True once an image of this natural [width, height] is on the page.
_IMAGE_SHOWN = (
    "([w, h]) => [...document.images].some(i => i.naturalWidth === w && i.naturalHeight === h)"
)
# The RGB of the centre pixel of the image of natural [width, height].
_CENTRE_PIXEL = """([w, h]) => {
    const image = [...document.images].find(i => i.naturalWidth === w && i.naturalHeight === h);
    const canvas = document.createElement("canvas");
    canvas.width = w;
    canvas.height = h;
    const context = canvas.getContext("2d");
    context.drawImage(image, 0, 0);
    return Array.from(context.getImageData(w >> 1, h >> 1, 1, 1).data.slice(0, 3));
}"""


@pytest.mark.browser
def test_jpeg_bytes_shown_through_the_adapter_reach_the_browser(
    image_on_a_page: tuple[viser.GuiImageHandle, typing.Any],
) -> None:
    image, page = image_on_a_page
    for size, rgb in (((37, 23), (220, 30, 30)), ((52, 31), (30, 30, 220))):
        show_jpeg(image, _jpeg(*size, rgb))
        page.wait_for_function(_IMAGE_SHOWN, arg=list(size), timeout=30_000)
        shown = page.evaluate(_CENTRE_PIXEL, list(size))
        assert np.abs(np.array(shown) - rgb).max() <= 12, shown


@pytest.mark.browser
def test_early_storage_reads_give_what_the_browser_remembers_before_it_counts_as_connected() -> (
    None
):
    """The read started at the websocket's opening is answered by the browser: nothing on a
    first visit, the stored value after a reload; viser's connect callback finds it waiting."""
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    reads = EarlyStorageReads(server, "leopard_test_key")
    seen: list[str | None] = []
    connected = threading.Semaphore(0)

    @server.on_client_connect
    def _remember(client: viser.ClientHandle) -> None:
        read = reads.take(client.client_id)
        seen.append("no read" if read is None else read.result(timeout=30))
        client.local_storage.set_item("leopard_test_key", f"visit {len(seen)}")
        connected.release()

    stored = "() => Object.keys(localStorage).some(k => k.includes('leopard_test_key'))"
    try:
        with chromium() as browser:
            page = browser.new_page()
            page.goto(f"http://127.0.0.1:{server.get_port()}")
            assert connected.acquire(timeout=60)
            page.wait_for_function(stored, timeout=30_000)
            page.reload()
            assert connected.acquire(timeout=60)
    finally:
        server.stop()
    assert seen == [None, "visit 1"]
    assert reads.take(12345) is None  # no connection of that id: nothing to hand out
