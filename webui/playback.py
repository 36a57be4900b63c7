"""Looping playback of a clip of pre-encoded frames, pushed to one browser by a thread.

The clock is plain arithmetic (tested without time passing); `Player` drives it from a daemon
thread and hands each new frame index to a callback, which swaps the image in the page.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0)


@dataclass
class PlaybackClock:
    """Where a looping clip is, as a float frame position.

    Attributes:
        n_frames: frames in the clip (>= 1).
        fps: frames per second at speed 1.
        speed: playback-rate multiplier.
        playing: whether `advance` moves the position.
        position: the current position in frames, in ``[0, n_frames)``.
    """

    n_frames: int
    fps: float
    speed: float = 1.0
    playing: bool = True
    position: float = 0.0

    def __post_init__(self) -> None:
        if self.n_frames < 1:
            raise ValueError(f"a clip needs at least one frame, got n_frames={self.n_frames}")
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        if not self.speed > 0:
            raise ValueError(f"speed must be positive, got {self.speed}")

    @property
    def frame(self) -> int:
        """The index of the frame to show now."""
        return int(self.position) % self.n_frames

    def advance(self, seconds: float) -> int:
        """Move on by ``seconds`` of wall time (if playing), looping at the end."""
        if self.playing:
            self.position = (self.position + seconds * self.fps * self.speed) % self.n_frames
        return self.frame

    def seek(self, frame: int) -> int:
        """Jump to ``frame`` (clamped into the clip)."""
        self.position = float(min(max(frame, 0), self.n_frames - 1))
        return self.frame


@dataclass
class Player:
    """Plays a `PlaybackClock` by calling ``show(frame)`` whenever the frame changes.

    One player per browser; `load` swaps in a new clip atomically with respect to the thread.
    """

    show: Callable[[int], None]
    tick_seconds: float = 1 / 60
    _clock: PlaybackClock | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None
    _shown: int = -1

    def load(self, n_frames: int, fps: float) -> None:
        """Start a new clip from its first frame, keeping the speed and play/pause state."""
        with self._lock:
            old = self._clock
            self._clock = PlaybackClock(
                n_frames=n_frames,
                fps=fps,
                speed=old.speed if old else 1.0,
                playing=old.playing if old else True,
            )
            # The caller shows frame 0 itself, straight away, together with the new labels.
            self._shown = 0

    def set_playing(self, playing: bool) -> None:
        with self._lock:
            if self._clock is not None:
                self._clock.playing = playing

    @property
    def playing(self) -> bool:
        return self._clock is None or self._clock.playing

    def set_speed(self, speed: float) -> None:
        with self._lock:
            if self._clock is not None:
                self._clock.speed = speed

    def seek(self, frame: int) -> None:
        with self._lock:
            if self._clock is not None:
                self._clock.seek(frame)

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="leopard-player", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def _next_frame(self, seconds: float) -> int | None:
        """Advance the clock; the frame to show, or None when it has not changed."""
        with self._lock:
            if self._clock is None:
                return None
            frame = self._clock.advance(seconds)
            if frame == self._shown:
                return None
            self._shown = frame
            return frame

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(self.tick_seconds):
            now = time.monotonic()
            frame = self._next_frame(now - last)
            last = now
            if frame is None:
                continue
            try:
                self.show(frame)
            except Exception:
                # The browser went away mid-frame; its session stops this player shortly.
                continue


def playback_fps(gym_id: str) -> float:
    """Steps per second at speed 1: slow enough to follow a grid world, real time for physics."""
    if "CliffWalking" in gym_id:
        return 4.0
    if "LunarLander" in gym_id:
        return 25.0
    return 20.0  # MuJoCo locomotion: dt = 0.05 s per step
