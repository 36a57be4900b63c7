"""The queue's first pairs, rendered before the first browser connects.

With a default token (``leopard ui --token``), the UI process asks the server, as soon as it
starts, for the open queries it would hand out first (highest priority, then oldest) and has
their pairs rendered into the on-disk cache and composed in memory. The first page load then
shows its pair at once instead of rendering it while the labeller waits. Leasing nothing, it
holds no query back from other labellers.
"""

from __future__ import annotations

import sys
import threading

from server.client import LeopardClient
from server.schemas import QueryPublic
from webui.pair_feed import ComposedPairs, PairFeed
from webui.render_ahead import ClipRenderer

QUERIES_LISTED = 200  # open queries read per (env, run) to find the first ones


def first_open_queries(api: LeopardClient, count: int) -> list[QueryPublic]:
    """The ``count`` open queries the server leases first: highest priority, then oldest."""
    queries = []
    for task in api.queue_stats().tasks:
        queries += api.list_queries(task.env, run=task.run, limit=QUERIES_LISTED)
    return sorted(queries, key=lambda query: (-query.priority, query.id))[:count]


class NoPage:
    """The session of a feed that serves no browser: problems go to the process's log."""

    def __init__(self, api: LeopardClient) -> None:
        self.api: LeopardClient | None = api

    def report(self, error: BaseException) -> None:
        raise error

    def notify(self) -> None:
        pass


def warm_up(
    server_url: str,
    token: str,
    renderer: ClipRenderer,
    composed: ComposedPairs,
    *,
    pairs: int,
    clip_height: int,
) -> int:
    """Prepare the first ``pairs`` pairs of the queue; returns how many were prepared.

    Raises:
        LeopardAPIError, ServerUnavailable: from the server.
    """
    with LeopardClient(server_url, token) as api:
        feed = PairFeed(NoPage(api), renderer, ahead=0, clip_height=clip_height, composed=composed)
        queries = first_open_queries(api, pairs)
        for query in queries:
            feed.prepare(query)
    return len(queries)


def start_warm_up(
    server_url: str,
    token: str,
    renderer: ClipRenderer,
    composed: ComposedPairs,
    *,
    pairs: int,
    clip_height: int,
) -> threading.Thread:
    """`warm_up` on a background thread; says in the log what it did (or why it could not)."""

    def run() -> None:
        try:
            done = warm_up(
                server_url, token, renderer, composed, pairs=pairs, clip_height=clip_height
            )
        except Exception as error:  # an optimisation: the pages render what they need anyway
            reason = f"{type(error).__name__}: {error}"
            print(
                f"leopard ui: the queue's first pairs were not rendered ahead: {reason}",
                file=sys.stderr,
                flush=True,
            )
        else:
            print(f"leopard ui: rendered the queue's first {done} pairs ahead", flush=True)

    thread = threading.Thread(target=run, name="leopard-warm-up", daemon=True)
    thread.start()
    return thread
