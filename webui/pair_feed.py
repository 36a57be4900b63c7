"""Leased queries, ready to show: the next pairs are rendered and composed before they are due.

The server holds at most one lease per labeller (leasing again renews the held query), so the
next query is known only once the current one is answered. To have it ready anyway, a background
thread looks ahead at the queries created after the one on screen (`get_query` of the following
ids: the server hands queries out by priority, then oldest first, so with equal priorities the
next lease is the next id) and renders and composes them into clips kept in memory, their
fragments cached on disk. When a lease matches a prepared pair, it shows at once; otherwise it is
prepared on the spot.

Composed pairs are also kept process-wide (`ComposedPairs`): a reload, a second tab or another
browser that leases a pair already composed shows it without decoding and composing again.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Protocol

from server.client import LeopardAPIError, LeopardClient
from server.schemas import EnvPublic, FragmentRef, QueryLease, QueryPublic
from trainer.envs.ref import env_of
from webui.frames import clip_size, decode_clip, encode_clip, side_by_side
from webui.playback import playback_fps
from webui.progress import in_task
from webui.render_ahead import ClipRenderer
from webui.render_cache import ClipKey

POLL_SECONDS = 2.0
PAIRS_KEPT = 64  # composed pairs kept in memory per process (a few MB of JPEG each at most)
PairKey = tuple[str, FragmentRef, FragmentRef, int, int]  # env, fragments, height, quality


class FeedSession(Protocol):
    """What a feed needs of its browser's session (`webui.session.Session`)."""

    @property
    def api(self) -> LeopardClient | None: ...

    def report(self, error: BaseException) -> None: ...

    def notify(self) -> None: ...


@dataclass(frozen=True)
class PreparedPair:
    """A query's two fragments as one clip, ready to show.

    Attributes:
        query_id: the query.
        env: its env's name.
        run: the run that asked it, if known.
        fragments: its (left, right) fragments.
        frames: JPEG frames of both side by side, ``max(len_a, len_b) + 1`` of them.
        fps: playback frames per second at speed 1.
        clip_width: pixel width of one of the two clips in the frames.
    """

    query_id: int
    env: str
    run: str | None
    fragments: tuple[FragmentRef, FragmentRef]
    frames: tuple[bytes, ...]
    fps: float
    clip_width: int


class ComposedPairs:
    """The latest composed pairs' JPEG frames, shared by every browser of a UI process.

    Args:
        kept: how many pairs to keep (the least recently used go first).
    """

    def __init__(self, kept: int = PAIRS_KEPT) -> None:
        self._kept = kept
        self._frames: OrderedDict[PairKey, tuple[bytes, ...]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: PairKey) -> tuple[bytes, ...] | None:
        with self._lock:
            frames = self._frames.get(key)
            if frames is not None:
                self._frames.move_to_end(key)
            return frames

    def put(self, key: PairKey, frames: tuple[bytes, ...]) -> None:
        with self._lock:
            self._frames[key] = frames
            self._frames.move_to_end(key)
            while len(self._frames) > self._kept:
                self._frames.popitem(last=False)


class PairFeed:
    """Leases queries for one labeller and keeps the likely next ones prepared.

    Args:
        session: the browser's session (API client, error line, listeners).
        renderer: the process-wide clip renderer.
        ahead: how many following queries to prepare (0: none, each pair renders when leased).
        clip_height: pixel height the clips are rendered at.
        quality: JPEG quality of the composed frames.
        composed: composed pairs shared with the process's other browsers (default: own).
    """

    def __init__(
        self,
        session: FeedSession,
        renderer: ClipRenderer,
        *,
        ahead: int = 3,
        clip_height: int = 240,
        quality: int = 80,
        composed: ComposedPairs | None = None,
    ) -> None:
        if ahead < 0:
            raise ValueError(f"ahead must be >= 0, got {ahead}")
        self.session = session
        self.renderer = renderer
        self.ahead = ahead
        self.clip_height = clip_height
        self.quality = quality
        self.composed = composed if composed is not None else ComposedPairs()
        self.empty = False  # the server had nothing to lease at the last try
        self.task: tuple[str, str | None] | None = None  # (env, run) chosen; None: any
        self._prepared: dict[int, PreparedPair] = {}
        self._last_id = 0
        self._envs: dict[str, EnvPublic] = {}
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="leopard-feed", daemon=True)

    @property
    def ready(self) -> int:
        """How many following queries are prepared."""
        with self._lock:
            return sum(query_id > self._last_id for query_id in self._prepared)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def take(self, lease: QueryLease | None = None) -> PreparedPair | None:
        """Lease the next query and return it ready to show; None when there is nothing to label.

        Args:
            lease: a lease already obtained (the answer's ``next``); None leases one now.

        Raises:
            LeopardAPIError, ServerUnavailable: from the server.
        """
        api = self._api()
        if lease is None:
            env, run = self.task or (None, None)
            lease = api.lease_query(env, run=run)
        if lease is None:
            self.empty = True
            return None
        self.empty = False
        fragments = (lease.fragment_a, lease.fragment_b)
        with self._lock:
            pair = self._prepared.pop(lease.query_id, None)
            self._last_id = max(self._last_id, lease.query_id)
            for stale in [q for q in self._prepared if q <= self._last_id]:
                del self._prepared[stale]
        if pair is None or pair.fragments != fragments:
            pair = self._prepare(api, lease.query_id, lease.env, lease.run, fragments)
        self._wake.set()  # look ahead from here
        return pair

    def prepare(self, query: QueryPublic) -> PreparedPair:
        """Render (through the caches) and compose ``query``'s pair, without leasing it."""
        fragments = (query.fragment_a, query.fragment_b)
        return self._prepare(self._api(), query.id, query.env, query.run, fragments)

    def wanted(self, env: str, run: str | None) -> bool:
        """Whether a pair of (env, run) belongs to the chosen task."""
        return in_task(self.task, env, run)

    def _api(self) -> LeopardClient:
        api = self.session.api
        if api is None:
            raise RuntimeError("the session is not signed in")
        return api

    def _run(self) -> None:
        # Woken by each lease, and every few seconds anyway: queries the trainer creates later
        # get prepared too, and a view with nothing on screen gets to lease again.
        while not self._stop.is_set():
            self._wake.wait(POLL_SECONDS)
            self._wake.clear()
            if self._stop.is_set():
                return
            self._look_ahead()
            self.session.notify()

    def _look_ahead(self) -> None:
        try:
            api = self._api()
            with self._lock:
                wanted = [self._last_id + k for k in range(1, self.ahead + 1)]
                wanted = [q for q in wanted if q not in self._prepared]
            for query_id in wanted:
                try:
                    query = api.get_query(query_id)
                except LeopardAPIError as error:
                    if error.status_code == 404:
                        return  # not created yet
                    raise
                full = query.answers_count >= query.answers_wanted
                if full or not self.wanted(query.env, query.run):
                    continue
                fragments = (query.fragment_a, query.fragment_b)
                pair = self._prepare(api, query.id, query.env, query.run, fragments)
                with self._lock:
                    if query.id > self._last_id:
                        self._prepared[query.id] = pair
        except Exception as error:  # looking ahead is an optimisation; say so and carry on
            self.session.report(error)

    def _env(self, api: LeopardClient, name: str) -> EnvPublic:
        if name not in self._envs:
            self._envs[name] = api.get_env(name)
        return self._envs[name]

    def env(self, name: str, *, fresh: bool = False) -> EnvPublic:
        """The server's description of env ``name`` (``fresh``: ask again, e.g. for its task)."""
        if fresh:
            self._envs.pop(name, None)
        return self._env(self._api(), name)

    def last_frames(self, env_name: str, fragments: tuple[FragmentRef, FragmentRef]) -> bytes:
        """One JPEG: the last frame of each fragment, side by side (rendered or from the cache)."""
        api = self._api()
        env = self._env(api, env_name)
        left, right = (self._clip(api, env, fragment).result()[-1] for fragment in fragments)
        picture = side_by_side(decode_clip([left]), decode_clip([right]))
        return encode_clip(picture, quality=self.quality)[0]

    def _clip(
        self, api: LeopardClient, env: EnvPublic, fragment: FragmentRef
    ) -> Future[list[bytes]]:
        width, height = clip_size(env.gym_id, height=self.clip_height)
        key = ClipKey(
            env=env.name,
            source="trajectory",
            item_id=str(fragment.trajectory_id),
            start=fragment.start,
            length=fragment.length,
            width=width,
            height=height,
        )
        return self.renderer.submit(
            key, env_of(env), lambda: api.get_trajectory_arrays(fragment.trajectory_id)
        )

    def _prepare(
        self,
        api: LeopardClient,
        query_id: int,
        env_name: str,
        run: str | None,
        fragments: tuple[FragmentRef, FragmentRef],
    ) -> PreparedPair:
        env = self._env(api, env_name)
        key: PairKey = (env_name, *fragments, self.clip_height, self.quality)
        frames = self.composed.get(key)
        if frames is None:
            left, right = (self._clip(api, env, fragment) for fragment in fragments)
            composed = side_by_side(decode_clip(left.result()), decode_clip(right.result()))
            frames = tuple(encode_clip(composed, quality=self.quality))
            self.composed.put(key, frames)
        return PreparedPair(
            query_id=query_id,
            env=env_name,
            run=run,
            fragments=fragments,
            frames=frames,
            fps=playback_fps(env.gym_id),
            clip_width=clip_size(env.gym_id, height=self.clip_height)[0],
        )
