"""One browser's state: its token, its API client, and the error line at the top of its page.

A token is asked for once and kept in the browser's localStorage, so a reload or a later visit
signs in by itself. Failures show as one plain sentence; a background thread keeps retrying, and
the line disappears when the cause goes away.
"""

from __future__ import annotations

import ipaddress
import threading
from collections.abc import Callable
from concurrent.futures import Future

import viser

from server.client import LeopardClient
from webui.errors import TokenMissing, describe, is_auth_error
from webui.viser_compat import peer_of

TOKEN_KEY = "leopard_token"
RETRY_SECONDS = 2.0
TOKEN_SECONDS = 5.0  # how long the browser may take to say which token it remembers
SIGNED_OUT = (
    "**Signed out.** Enter a labeller token to sign in (as yourself or someone else); this "
    "browser no longer remembers the last one."
)


def is_local(client: viser.ClientHandle) -> bool:
    """Whether ``client``'s browser runs on this machine: a loopback peer, not behind a proxy
    (a reverse proxy on this host would make every browser look local)."""
    peer = peer_of(client)
    if peer.host is None or peer.forwarded:
        return False
    try:
        address = ipaddress.ip_address(peer.host)
    except ValueError:
        return False
    mapped = getattr(address, "ipv4_mapped", None)  # ::ffff:127.0.0.1 on a dual-stack socket
    return bool((mapped or address).is_loopback)


class Session:
    """Signs one browser in and reports problems to it.

    Args:
        client: the browser.
        server_url: the feedback server.
        default_token: the token from the command line, used when the browser has none and
            runs on this machine (`is_local`); everyone else signs in with their own.
        on_signed_in: called (once) with the session when the first sign-in succeeds.
        early_token: the remembered token, read when the browser's websocket opened
            (`webui.viser_compat.EarlyStorageReads`); None asks the browser now.
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        *,
        server_url: str,
        default_token: str | None,
        on_signed_in: Callable[[Session], None],
        early_token: Future[str | None] | None = None,
    ) -> None:
        self.client = client
        self.server_url = server_url
        self.api: LeopardClient | None = None
        self.labeller = ""
        self.role = ""
        self.listeners: list[Callable[[], None]] = []
        self._default_token = default_token
        self._on_signed_in = on_signed_in
        self._early_token = early_token
        self._closed = threading.Event()
        self._wake = threading.Event()
        self._sign_in_lock = threading.Lock()
        gui = client.gui
        self.gui_error = gui.add_markdown("", visible=False, order=-100)
        self.gui_token = gui.add_text("Token", initial_value="", visible=False, order=-99)
        self.gui_sign_in = gui.add_button("Sign in", visible=False, order=-98)
        self.gui_sign_in.on_click(self._on_sign_in)

    def _on_sign_in(self, _event: object) -> None:
        self._try_token(self.gui_token.value.strip())

    def start(self) -> None:
        """Sign in from the remembered or default token, retrying in the background."""
        threading.Thread(target=self._sign_in_loop, name="leopard-sign-in", daemon=True).start()

    def close(self) -> None:
        self._closed.set()
        self._wake.set()
        if self.api is not None:
            self.api.close()

    def sign_out(self) -> None:
        """Forget the token, here and in the browser's storage; the token form asks anew."""
        with self._sign_in_lock:
            api, self.api = self.api, None
            self.labeller = self.role = ""
            self.listeners.clear()
            # An empty token, not none: the next visit asks instead of using the default one.
            self.client.local_storage.set_item(TOKEN_KEY, "")
        if api is not None:
            api.close()
        self._ask_signed_out()

    def _ask_signed_out(self) -> None:
        self.gui_error.content = SIGNED_OUT
        self.gui_error.visible = True
        self.gui_token.visible = True
        self.gui_sign_in.visible = True

    def report(self, error: BaseException) -> None:
        """Show a view's ``error`` as one plain sentence (and the token form when the token is at
        fault). Signed out, it is dropped: a request the sign-out cut off fails late, and its
        sentence would replace the sign-in prompt."""
        if self.api is not None:  # views exist only once signed in
            self._show(error)

    def _show(self, error: BaseException) -> None:
        self.gui_error.content = describe(error, server_url=self.server_url)
        self.gui_error.visible = True
        asks_token = is_auth_error(error)
        self.gui_token.visible = asks_token
        self.gui_sign_in.visible = asks_token

    def clear_error(self) -> None:
        # Signed out, the prompt stays: a reply still in flight from before must not hide it.
        if self.gui_error.visible and self.api is not None:
            self.gui_error.visible = False
            self.gui_token.visible = False
            self.gui_sign_in.visible = False

    def notify(self) -> None:
        """Tell the views that something they show changed."""
        for listener in self.listeners:
            listener()

    def _remembered_token(self) -> str | None:
        try:
            if self._early_token is not None:
                return self._early_token.result(timeout=TOKEN_SECONDS)
            return self.client.local_storage.get_item(TOKEN_KEY, timeout=TOKEN_SECONDS)
        except (RuntimeError, TimeoutError):
            return None

    def _sign_in_loop(self) -> None:
        remembered = self._remembered_token()
        if remembered == "":  # what signing out leaves: ask, not sign in with the default
            self._ask_signed_out()
            return
        # The default token only for a browser on this machine; others sign in themselves.
        token = remembered or (self._default_token if is_local(self.client) else None)
        while not self._closed.is_set() and self.api is None:
            if token is None:
                self._show(TokenMissing())
                return  # the Sign in button takes it from here
            if self._try_token(token):
                return
            if self.gui_token.visible:
                return  # the token was rejected: wait for the person to type another
            self._wake.wait(RETRY_SECONDS)

    def _try_token(self, token: str) -> bool:
        with self._sign_in_lock:  # the retry thread and the Sign in button may race
            return self._sign_in(token)

    def _sign_in(self, token: str) -> bool:
        """Check ``token`` with the server; on success it replaces any earlier one."""
        if not token:
            self._show(TokenMissing())
            return False
        api = LeopardClient(self.server_url, token)
        try:
            me = api.whoami()
        except Exception as error:
            api.close()
            self._show(error)
            return False
        self.client.local_storage.set_item(TOKEN_KEY, token)
        self.labeller, self.role = me.name, me.role
        first, earlier, self.api = self.api is None, self.api, api
        if earlier is not None:
            earlier.close()  # a revoked token was replaced from the form
        self.clear_error()
        if first:
            self._on_signed_in(self)
        return True
