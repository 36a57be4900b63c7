"""The viser app: one server process, a separate state for every browser that connects.

Each browser gets a `Session` (token, API client, error line) and, once signed in, three tabs:
Label, Demonstrations, Training. Rendering is shared by every browser through one `ClipRenderer`
and its on-disk cache.
"""

from __future__ import annotations

import tempfile
import threading
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import viser

from webui.demos_view import DemonstrationsView
from webui.labelling import CLIP_FILLS_WIDTH, LabellingView
from webui.pair_feed import ComposedPairs, PairFeed
from webui.render_ahead import ClipRenderer, RenderFunction
from webui.render_cache import FrameCache
from webui.session import TOKEN_KEY, Session
from webui.training_view import TrainingView
from webui.viser_compat import EarlyStorageReads
from webui.warm_up import start_warm_up

# A page for labellers, not viser's debugging panel. Hidden: viser's upload toast ("File
# uploaded successfully." once the bytes arrived, whether or not the server then stored them;
# the demonstrations tab says what happened, in one place), its configuration & diagnostics
# button (websocket URL, scene tree), and its warning about software WebGL (the page shows
# clips as pictures; it draws nothing in 3D).
PAGE_STYLE = (
    "<style>"
    ".mantine-Notification-root:has(.tabler-icon-check) {display:none}"
    ".mantine-Notification-root[style*='orange'] {display:none}"
    "button:has(.tabler-icon-adjustments) {display:none}"
    f"{CLIP_FILLS_WIDTH}"
    "</style>"
)
PANEL_WIDTH = 1360  # pixels: the clips are the point of the page, so they take its width


class Removable(Protocol):
    def remove(self) -> None: ...


@dataclass(frozen=True)
class UIConfig:
    """How `leopard ui` runs.

    Attributes:
        server_url: the feedback server, e.g. ``http://127.0.0.1:8000``.
        host: interface the UI listens on.
        port: port the UI listens on.
        token: labeller token used when a browser has none remembered.
        cache_dir: where rendered clips are kept (default: a per-user temporary directory).
        clip_height: height in pixels of one rendered clip (its width follows the env's aspect).
        ahead: pairs each browser keeps rendered beyond the one on screen (0: render on demand).
    """

    server_url: str
    host: str = "127.0.0.1"
    port: int = 8080
    token: str | None = None
    cache_dir: Path = field(default_factory=lambda: Path(tempfile.gettempdir()) / "leopard-clips")
    clip_height: int = 240
    ahead: int = 3

    def __post_init__(self) -> None:
        if not self.server_url.startswith(("http://", "https://")):
            raise ValueError(f"server_url must start with http:// or https://: {self.server_url}")
        if not 0 < self.port < 65536:
            raise ValueError(f"port must lie in 1..65535, got {self.port}")
        if not 16 <= self.clip_height <= 480:
            raise ValueError(f"clip_height must lie in 16..480 pixels, got {self.clip_height}")
        if self.ahead < 0:
            raise ValueError(f"ahead must be >= 0, got {self.ahead}")


class BrowserState:
    """Everything one browser owns; built on connect, torn down on disconnect."""

    def __init__(
        self,
        client: viser.ClientHandle,
        config: UIConfig,
        renderer: ClipRenderer,
        composed: ComposedPairs,
        early_token: Future[str | None] | None = None,
    ):
        self.client = client
        self.renderer = renderer
        self.composed = composed
        self.config = config
        self.views: list[LabellingView | DemonstrationsView | TrainingView] = []
        self.feed: PairFeed | None = None
        self._page: list[Removable] = []  # what signing out takes off the page
        self.session = Session(
            client,
            server_url=config.server_url,
            default_token=config.token,
            on_signed_in=self._build_tabs,
            early_token=early_token,
        )

    def start(self) -> None:
        self.session.start()

    def stop(self) -> None:
        self.session.close()
        self._stop_views()

    def _stop_views(self) -> None:
        if self.feed is not None:
            self.feed.stop()
        for view in self.views:
            view.stop()
        self.feed, self.views = None, []

    def sign_out(self) -> None:
        """Take the tabs off the page and ask for a token (another labeller may sign in)."""
        self._stop_views()
        with self.client.atomic():
            for handle in self._page:
                handle.remove()
        self._page = []
        self.session.sign_out()

    def _on_sign_out(self, _event: object) -> None:
        self.sign_out()

    def _build_tabs(self, session: Session) -> None:
        """The page, the first pair first: the Label tab goes out and shows its pair before the
        other tabs are built and before any view starts polling the server."""
        gui = self.client.gui
        self.feed = PairFeed(
            session,
            self.renderer,
            ahead=self.config.ahead,
            clip_height=self.config.clip_height,
            composed=self.composed,
        )
        with self.client.atomic():
            style = gui.add_html(PAGE_STYLE, order=-91)
            sign_out = gui.add_button(
                f"Signed in as {session.labeller} · sign out / switch labeller",
                color="gray",
                icon=viser.Icon.LOGOUT,
                order=-90,
            )
            sign_out.on_click(self._on_sign_out)
            tabs = gui.add_tab_group()
            with tabs.add_tab("Label", viser.Icon.THUMB_UP):
                labelling = LabellingView(self.client, session, self.feed)
        self._page = [style, sign_out, tabs]
        labelling.refresh()
        with self.client.atomic():
            with tabs.add_tab("Demonstrations", viser.Icon.VIDEO):
                demos = DemonstrationsView(
                    self.client, session, self.renderer, clip_height=self.config.clip_height
                )
            with tabs.add_tab("Training", viser.Icon.CHART_LINE):
                training = TrainingView(self.client, session)
        self.views = [labelling, demos, training]
        session.listeners.append(labelling.refresh)
        for view in self.views:
            view.start()
        self.feed.start()


def build_server(config: UIConfig, *, render: RenderFunction | None = None) -> viser.ViserServer:
    """Start the viser server for ``config``; each connecting browser gets a `BrowserState`."""
    server = viser.ViserServer(
        host=config.host, port=config.port, label="LEOPARD feedback studio", verbose=False
    )
    server.gui.configure_theme(show_logo=False, show_share_button=False)
    server.gui.main_panel.dock_left()
    server.gui.main_panel.set_width(PANEL_WIDTH)
    renderer = ClipRenderer(FrameCache(config.cache_dir), render=render)
    composed = ComposedPairs()
    tokens = EarlyStorageReads(server, TOKEN_KEY)  # before any browser connects
    if config.token:
        start_warm_up(
            config.server_url,
            config.token,
            renderer,
            composed,
            pairs=config.ahead + 1,
            clip_height=config.clip_height,
        )
    states: dict[int, BrowserState] = {}
    lock = threading.Lock()

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        state = BrowserState(
            client, config, renderer, composed, early_token=tokens.take(client.client_id)
        )
        with lock:
            states[client.client_id] = state
        state.start()

    @server.on_client_disconnect
    def _(client: viser.ClientHandle) -> None:
        with lock:
            state = states.pop(client.client_id, None)
        if state is not None:
            state.stop()

    return server
