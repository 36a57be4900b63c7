"""The one place the web UI reaches into viser's private names.

viser 1.1 keeps three things the UI needs out of its public API: the literal types of hotkeys
and button colours (``viser._messages``), a way to show an image that is JPEG already (the
public ``image`` setter takes an array and encodes it again), and where a browser's websocket
comes from (`peer_of`). `tests/webui/test_viser_compat.py`
checks both against the installed viser, the second in a browser, and pyproject.toml pins viser
to the versions it passed on: upgrade viser there and run that test first.
"""

from __future__ import annotations

from dataclasses import dataclass

import viser
from viser._messages import HotkeyKey, LiteralColor

__all__ = ["HotkeyKey", "LiteralColor", "Peer", "peer_of", "show_jpeg"]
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
