"""Render clips ahead of time on one background thread, through the on-disk cache.

MuJoCo's EGL contexts belong to the thread that made them, and the machine's cores are shared,
so every render in a UI process runs on one worker thread. Requests for a clip that is already
being rendered share that work.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Protocol

import numpy as np

from trainer.envs.ref import EnvRef
from webui.frames import encode_clip
from webui.render_cache import ClipKey, FrameCache

Arrays = Mapping[str, np.ndarray]


class RenderFunction(Protocol):
    """`trainer.envs.render.render_fragment`'s signature: uint8 ``[length + 1, H, W, 3]``."""

    def __call__(
        self,
        env: EnvRef | str,
        arrays: Arrays,
        start: int,
        length: int,
        /,
        *,
        width: int,
        height: int,
    ) -> np.ndarray: ...


def default_render_function() -> RenderFunction:
    """The UI's renderer: the environments' one, with MuJoCo sped up (see `webui.fast_render`)."""
    from webui.fast_render import FastRenderer

    return FastRenderer()


class ClipRenderer:
    """Turns `ClipKey`s into JPEG frames, rendering each at most once.

    Args:
        cache: where encoded clips are kept.
        render: the renderer (default: the environments' `render_fragment`).
        quality: JPEG quality of cached frames.
        arrays_kept: how many items' arrays stay in memory (fragments of one trajectory share them).
    """

    def __init__(
        self,
        cache: FrameCache,
        *,
        render: RenderFunction | None = None,
        quality: int = 90,
        arrays_kept: int = 16,
    ) -> None:
        self.cache = cache
        self._render = render
        self.quality = quality
        self._arrays_kept = arrays_kept
        self._arrays: OrderedDict[tuple[str, str], Arrays] = OrderedDict()
        self._pending: dict[ClipKey, Future[list[bytes]]] = {}
        self._lock = threading.Lock()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="leopard-render")

    def submit(
        self, key: ClipKey, gym_id: EnvRef | str, fetch: Callable[[], Arrays]
    ) -> Future[list[bytes]]:
        """Schedule ``key`` for rendering (a no-op when cached or already scheduled).

        Args:
            key: the clip.
            gym_id: the env that renders it (an `EnvRef`, or a leopard id such as
                ``leopard/HalfCheetah-v4``).
            fetch: downloads the item's arrays when they are not in memory.
        """
        cached = self.cache.get(key)
        if cached is not None:
            done: Future[list[bytes]] = Future()
            done.set_result(cached)
            return done
        with self._lock:
            future = self._pending.get(key)
            if future is None:
                future = self._executor.submit(self._render_and_store, key, gym_id, fetch)
                self._pending[key] = future
                future.add_done_callback(lambda _: self._forget(key))
            return future

    def shutdown(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)

    def _forget(self, key: ClipKey) -> None:
        with self._lock:
            self._pending.pop(key, None)

    def _item_arrays(self, key: ClipKey, fetch: Callable[[], Arrays]) -> Arrays:
        item = (key.source, key.item_id)
        arrays = self._arrays.get(item)
        if arrays is None:
            arrays = fetch()
            self._arrays[item] = arrays
            if len(self._arrays) > self._arrays_kept:
                self._arrays.popitem(last=False)
        self._arrays.move_to_end(item)
        return arrays

    def _render_and_store(
        self, key: ClipKey, gym_id: EnvRef | str, fetch: Callable[[], Arrays]
    ) -> list[bytes]:
        cached = self.cache.get(key)  # another process may have rendered it meanwhile
        if cached is not None:
            return cached
        if self._render is None:
            self._render = default_render_function()
        frames = self._render(
            gym_id,
            self._item_arrays(key, fetch),
            key.start,
            key.length,
            width=key.width,
            height=key.height,
        )
        jpegs = encode_clip(np.ascontiguousarray(frames, dtype=np.uint8), quality=self.quality)
        self.cache.put(key, jpegs)
        return jpegs
