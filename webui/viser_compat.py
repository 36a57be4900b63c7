"""The one place the web UI reaches into viser's private names.

viser 1.1 keeps four things the UI needs out of its public API: the literal types of hotkeys
and button colours (``viser._messages``), a way to show an image that is JPEG already (the
public ``image`` setter takes an array and encodes it again), where a browser's websocket
comes from (`peer_of`), and reading the browser's localStorage as soon as its websocket opens
(`EarlyStorageReads`: viser's own ``get_item`` needs the client handle, which viser makes only
after the browser's 3D view reported its camera, a second or more later on a busy machine).
`tests/webui/test_viser_compat.py`
checks both against the installed viser, the second in a browser, and pyproject.toml pins viser
to the versions it passed on: upgrade viser there and run that test first.
"""

from __future__ import annotations

import threading
import uuid
from concurrent.futures import Future
from dataclasses import dataclass

import viser
from viser._messages import (
    HotkeyKey,
    LiteralColor,
    LocalStorageGetItemRequestMessage,
    LocalStorageGetItemResponseMessage,
)

__all__ = ["EarlyStorageReads", "HotkeyKey", "LiteralColor", "Peer", "peer_of", "show_jpeg"]
FORWARDING_HEADERS = ("Forwarded", "X-Forwarded-For", "X-Real-IP")


@dataclass(frozen=True)
class Peer:
    """Where a browser's websocket comes from, as this process sees it."""

    host: str | None  # the TCP peer's address; None once the connection is gone
    forwarded: bool  # the upgrade request carries a proxy's forwarding header


def peer_of(client: viser.ClientHandle) -> Peer:
    """The TCP peer of ``client``'s websocket (viser keeps the raw connections per client id,
    registered before its connect callbacks run)."""
    connections = client._viser_server._websock_server._live_connections
    connection = connections.get(client.client_id)
    if connection is None:
        return Peer(host=None, forwarded=False)
    address = connection.remote_address
    headers = connection.request.headers if connection.request is not None else {}
    return Peer(
        host=str(address[0]) if address else None,
        forwarded=any(name in headers for name in FORWARDING_HEADERS),
    )


def show_jpeg(image: viser.GuiImageHandle, jpeg: bytes) -> None:
    """Show already-encoded JPEG bytes in ``image``, without decoding and re-encoding them.

    The bytes go straight into the handle's synced ``_data`` prop, which viser sends to the
    browser as the image's content. ``image`` must have been added with ``format="jpeg"``.
    """
    image._data = jpeg


class EarlyStorageReads:
    """Reads one localStorage key of every browser the moment its websocket opens.

    The request goes out with viser's first messages, so the browser answers while it is still
    setting up its page; `take` hands the answer (a future) to whoever handles that client.

    Args:
        server: the viser server.
        key: the localStorage key to read (viser namespaces it as ``get_item`` does).
    """

    def __init__(self, server: viser.ViserServer, key: str) -> None:
        self.key = key
        self._reads: dict[int, Future[str | None]] = {}
        self._lock = threading.Lock()
        websockets = server._websock_server
        websockets.on_client_connect(self._on_open)
        websockets.on_client_disconnect(self._on_close)

    def take(self, client_id: int) -> Future[str | None] | None:
        """The read started for ``client_id`` (None when none was: a connection from before)."""
        with self._lock:
            return self._reads.pop(client_id, None)

    def _on_open(self, connection: viser.infra.WebsockClientConnection) -> None:
        read: Future[str | None] = Future()
        request = uuid.uuid4().hex

        def answered(_client: int, message: LocalStorageGetItemResponseMessage) -> None:
            if message.request_uuid != request or read.done():
                return
            if message.error is not None:
                read.set_exception(RuntimeError(f"localStorage: {message.error}"))
            else:
                read.set_result(message.value)

        with self._lock:
            self._reads[connection.client_id] = read
        connection.register_handler(LocalStorageGetItemResponseMessage, answered)
        connection.queue_message(
            LocalStorageGetItemRequestMessage(key=self.key, request_uuid=request)
        )

    def _on_close(self, connection: viser.infra.WebsockClientConnection) -> None:
        read = self.take(connection.client_id)
        if read is not None and not read.done():
            read.set_exception(RuntimeError("the browser disconnected"))
