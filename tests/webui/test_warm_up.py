"""`webui.warm_up`: the pairs the server hands out first are ready before any browser asks."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.support.server_process import ServerProcess
from tests.webui.support import make_queries, register_env
from webui.pair_feed import ComposedPairs, PairFeed
from webui.render_ahead import ClipRenderer
from webui.render_cache import FrameCache
from webui.warm_up import NoPage, warm_up

ENV = "leopard/CliffWalking-v0"
HEIGHT = 48


def _no_rendering(*_args: object, **_kwargs: object) -> np.ndarray:
    raise AssertionError("rendered, though the pair should have been ready")


def test_the_first_pairs_are_rendered_and_composed_before_any_lease(
    server: ServerProcess, tmp_path: Path
) -> None:
    register_env(server.client("admin"), ENV)
    trainer = server.client("trainer")
    ids = make_queries(trainer, ENV, 5)
    trainer.update_queries(priorities={ids[3]: 100.0})  # now handed out first, then ids[0]
    cache = tmp_path / "cache"
    composed = ComposedPairs()
    renderer = ClipRenderer(FrameCache(cache))
    token = server.tokens["labeller"]
    assert warm_up(server.url, token, renderer, composed, pairs=2, clip_height=HEIGHT) == 2

    labeller = server.client("labeller")
    # A page's feed that cannot render: what it shows must come from the warm-up.
    feed = PairFeed(
        NoPage(labeller),
        ClipRenderer(FrameCache(cache), render=_no_rendering),
        ahead=0,
        clip_height=HEIGHT,
        composed=composed,
    )
    first = feed.take()
    assert first is not None and first.query_id == ids[3]
    labeller.answer_query(ids[3], "a", 1.0)
    # The next one from the disk cache alone (a UI process restarted after the warm-up).
    feed.composed = ComposedPairs()
    second = feed.take()
    assert second is not None and second.query_id == ids[0]
    assert len(second.frames) == second.fragments[0].length + 1
