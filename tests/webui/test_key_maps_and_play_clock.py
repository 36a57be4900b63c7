"""The arrow keys of playable envs, real-time play's default rate, and its clock."""

from __future__ import annotations

import threading

import gymnasium
import pytest

import trainer.envs  # noqa: F401  (registers the leopard envs)
from trainer.envs.ref import EnvRef
from webui.key_maps import MAX_REALTIME_RATE, key_map, realtime_rate
from webui.play_clock import PlayClock


def test_cliff_walking_waits_for_an_arrow_and_lunar_lander_does_nothing_until_one() -> None:
    with EnvRef("leopard/CliffWalking-v0").make() as cliff:
        cliff_keys = key_map("leopard/CliffWalking-v0", cliff.action_space)
    assert cliff_keys is not None and cliff_keys.idle is None
    assert cliff_keys.action_of("arrowdown") == 2  # gymnasium's CliffWalking: 2 is down
    assert "waits for the first arrow" in cliff_keys.idle_text()
    lander_keys = key_map("leopard/LunarLander-v3", gymnasium.spaces.Discrete(4))
    assert lander_keys is not None and lander_keys.idle == 0
    assert lander_keys.action_of("arrowup") == 2  # the main engine
    assert "do nothing" in lander_keys.idle_text()


def test_small_discrete_envs_get_the_arrows_in_order_and_others_none() -> None:
    keys = key_map("Other-v0", gymnasium.spaces.Discrete(3, start=1))
    assert keys is not None
    assert [(k.key, k.action) for k in keys.keys] == [
        ("arrowup", 1),
        ("arrowright", 2),
        ("arrowdown", 3),
    ]
    assert key_map("Other-v0", gymnasium.spaces.Discrete(5)) is None
    assert key_map("Other-v0", gymnasium.spaces.Box(-1, 1, (2,))) is None


def test_the_real_time_rate_is_the_render_fps_capped_for_a_person() -> None:
    with EnvRef("leopard/CliffWalking-v0").make() as cliff:
        assert realtime_rate(cliff.metadata) == 4  # CliffWalking's render_fps
    assert realtime_rate({"render_fps": 50}) == MAX_REALTIME_RATE
    assert realtime_rate({}) == MAX_REALTIME_RATE
    assert realtime_rate({"render_fps": None}) == MAX_REALTIME_RATE


def test_the_clock_ticks_until_its_tick_says_stop() -> None:
    calls: list[int] = []
    done = threading.Event()

    def tick() -> bool:
        calls.append(len(calls))
        if len(calls) == 5:
            done.set()
            return False
        return True

    clock = PlayClock(tick, rate=200, name="test-clock")
    clock.start()
    assert done.wait(timeout=30)
    clock.join(timeout=30)
    assert calls == [0, 1, 2, 3, 4] and not clock.running


def test_a_stopped_clock_ticks_no_more_and_a_bad_rate_is_refused() -> None:
    ticks = threading.Semaphore(0)

    def tick() -> bool:
        ticks.release()
        return True

    clock = PlayClock(tick, rate=200, name="test-clock")
    clock.start()
    assert ticks.acquire(timeout=30)
    clock.stop()
    clock.join(timeout=30)
    assert not clock.running
    with pytest.raises(ValueError, match="above 0 steps per second"):
        clock.set_rate(0)
