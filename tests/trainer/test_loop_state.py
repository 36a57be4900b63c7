"""The loop's own state: it round-trips through a directory, and a stopped run resumes there."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback

from oracle.ground_truth import preference_rewards_for
from oracle.synthetic import SyntheticFeedback
from tests.support.cliff_walks import CLIFF
from trainer.config import LoopConfig
from trainer.envs.ref import EnvRef
from trainer.interrupt import StopRequested
from trainer.loop import LeopardLoop, agent_optimizers
from trainer.loop_state import AgentPhase, LoopState
from trainer.parts import build_loop_parts, load_loop_parts
from trainer.reward_training import RewardTrainingResult
from trainer.types import Fragment, Preference, Trajectory

# One iteration of 2048 agent steps: 4 CliffWalking envs x 2 PPO rollouts of 256 steps each.
CONFIG = LoopConfig(rollout_steps=4096, iterations=1, queries_per_iteration=6)


def trajectory(seed: int) -> Trajectory:
    rng = np.random.default_rng(seed)
    return Trajectory(rng.integers(0, 48, 6), rng.integers(0, 4, 5), rng.normal(size=5))


def assert_same(mine: list[Trajectory], theirs: list[Trajectory]) -> None:
    assert len(mine) == len(theirs)
    for a, b in zip(mine, theirs, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.rewards, b.rewards)


def test_state_round_trips_and_shares_files_with_the_previous_checkpoint(tmp_path: Path) -> None:
    rng = np.random.default_rng(42)
    rng.random(3)
    pool = [trajectory(0), trajectory(1)]
    preference = Preference(Fragment(0, 1, 2), Fragment(1, 0, 3), "b")
    phase = AgentPhase(
        target_timesteps=5000,
        reward_training=RewardTrainingResult((0.5, 0.25), "converged", 64),
        feedback_counts={"preferences": 1},
        episodes=[trajectory(3)],
        reward_scale=12.5,
    )
    state = LoopState(
        started=True,
        iteration=2,
        pool=pool,
        pool_iterations=[0, 1],
        new_trajectories=[trajectory(2)],
        preferences=[preference],
        rng_state=dict(rng.bit_generator.state),
        agent_phase=phase,
    )
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    second.mkdir()
    LoopState(started=True, pool=pool[:1], pool_iterations=[0]).save(first)
    state.save(second, previous=first)
    loaded = LoopState.load(second)

    assert (loaded.started, loaded.iteration, loaded.preferences) == (True, 2, [preference])
    assert loaded.pool_iterations == [0, 1]
    assert_same(loaded.pool, pool)
    assert_same(loaded.new_trajectories, state.new_trajectories)
    assert loaded.agent_phase is not None
    assert loaded.agent_phase.reward_training == phase.reward_training
    assert loaded.agent_phase.target_timesteps == 5000
    assert loaded.agent_phase.reward_scale == 12.5  # a resumed phase pays as it did
    assert_same(loaded.agent_phase.episodes, phase.episodes)
    resumed = np.random.default_rng()
    resumed.bit_generator.state = loaded.rng_state
    np.testing.assert_array_equal(resumed.random(4), rng.random(4))
    # The trajectory both checkpoints hold is one file on disk, linked, not written twice.
    shared = {p.name: p.stat().st_ino for p in (first / "trajectories").iterdir()}
    linked = {p.name: p.stat().st_ino for p in (second / "trajectories").iterdir()}
    assert len(shared) == 1 and len(linked) == 4
    assert all(linked[name] == inode for name, inode in shared.items())


class StopAfter(BaseCallback):
    """Sets ``event`` once the agent has taken ``steps`` more env steps."""

    def __init__(self, event: threading.Event, steps: int) -> None:
        super().__init__()
        self.event, self.steps, self.start = event, steps, 0

    def _on_training_start(self) -> None:
        self.start = self.model.num_timesteps

    def _on_step(self) -> bool:
        if self.model.num_timesteps - self.start >= self.steps:
            self.event.set()
        return True


def make_loop(parts_dir: Path | None, stop: threading.Event, **kwargs: object) -> LeopardLoop:
    source = SyntheticFeedback(
        rng=np.random.default_rng(1), step_rewards=preference_rewards_for(EnvRef(CLIFF))
    )
    parts = (
        build_loop_parts(EnvRef(CLIFF), CONFIG)
        if parts_dir is None
        else load_loop_parts(EnvRef(CLIFF), CONFIG, parts_dir)
    )
    return LeopardLoop(
        CONFIG,
        source,
        parts,
        rng=np.random.default_rng(2),
        stop=stop,
        **kwargs,  # type: ignore[arg-type]
    )


def test_agent_training_stopped_part_way_resumes_where_it_stopped(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    stop = threading.Event()
    loop = make_loop(None, stop, agent_callback=StopAfter(stop, 1100))
    loop.start()
    with pytest.raises(StopRequested, match=r"of \d+ agent steps in iteration 1"):
        loop.iterate()
    phase = loop.state.agent_phase
    assert phase is not None and loop.iteration == 1
    stopped_at = loop.parts.agent.num_timesteps
    # Stopped at the next env step (4 envs), well short of the phase's 2048 steps.
    assert 1100 <= stopped_at - (phase.target_timesteps - 2048) <= 1108
    assert len(phase.episodes) == 4  # 4 envs x one 250-step episode
    loop.state_dict().save(tmp_path)
    loop.parts.save(tmp_path)

    resumed = make_loop(tmp_path, threading.Event())
    resumed.load_state_dict(LoopState.load(tmp_path))
    assert resumed.parts.agent.num_timesteps == stopped_at
    report = resumed.iterate()
    assert report.iteration == 1
    assert report.reward_training == phase.reward_training  # not trained a second time
    assert resumed.parts.agent.num_timesteps >= phase.target_timesteps
    assert len(report.agent_returns) == 8  # 4 before the stop, 4 after it
    assert resumed.state.agent_phase is None
    assert len(resumed.new_trajectories) == 8
    # The pool knows when each of its trajectories was collected: all by the random rollouts.
    assert resumed.state.pool_iterations == [0] * len(resumed.pool)


class StopAtFirstUpdate(BaseCallback):
    """Sets ``event`` when the first rollout is collected, just before PPO's update starts,
    and keeps the weights as they were then."""

    def __init__(self, event: threading.Event) -> None:
        super().__init__()
        self.event = event
        self.weights: list[torch.Tensor] = []

    def _on_rollout_end(self) -> None:
        if not self.event.is_set():
            self.weights = [p.detach().clone() for p in self.model.policy.parameters()]
            self.event.set()

    def _on_step(self) -> bool:
        return True


def test_a_stop_during_the_agent_update_ends_it_before_the_next_gradient_step(
    tmp_path: Path,
) -> None:
    torch.set_num_threads(1)
    stop = threading.Event()
    watcher = StopAtFirstUpdate(stop)
    loop = make_loop(None, stop, agent_callback=watcher)
    loop.start()
    with pytest.raises(StopRequested, match="before a gradient step"):
        loop.iterate()
    after = list(loop.parts.agent.policy.parameters())
    assert all(torch.equal(a, b) for a, b in zip(after, watcher.weights, strict=True))
    phase = loop.state.agent_phase
    assert phase is not None
    assert len(phase.episodes) == 4  # the first rollout's episodes are kept
    loop.state_dict().save(tmp_path)
    loop.parts.save(tmp_path)

    resumed = make_loop(tmp_path, threading.Event())
    resumed.load_state_dict(LoopState.load(tmp_path))
    report = resumed.iterate()
    assert resumed.parts.agent.num_timesteps >= phase.target_timesteps
    assert len(report.agent_returns) == 8
    # The hooks went with the stopped phase: optimisers of the resumed agent step freely.
    assert all(not opt._optimizer_step_pre_hooks for opt in agent_optimizers(loop.parts.agent))


def test_a_stop_during_reward_training_leaves_no_agent_phase() -> None:
    stop = threading.Event()
    loop = make_loop(None, stop)
    loop.start()
    stop.set()
    with pytest.raises(StopRequested, match="reward-model training"):
        loop.iterate()
    assert loop.state.agent_phase is None  # nothing to resume mid-phase: repeat the iteration


def test_parts_resume_on_the_configured_device(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # CI has no GPU, so SB3's loader (the external boundary) is watched for the device it is
    # asked for; without CUDA it falls back to the CPU, as SB3 itself does.
    build_loop_parts(EnvRef(CLIFF), CONFIG).save(tmp_path)
    asked: list[str] = []
    real_load = PPO.load.__func__  # type: ignore[attr-defined]

    def load(cls: type[PPO], path: Path, env: object = None, device: str = "auto", **kw: object):
        asked.append(device)
        return real_load(cls, path, env=env, device=device, **kw)

    monkeypatch.setattr(PPO, "load", classmethod(load))
    parts = load_loop_parts(EnvRef(CLIFF), CONFIG.model_copy(update={"device": "cuda"}), tmp_path)
    assert asked == ["cuda"]
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert parts.reward_model.device.type == parts.agent.device.type == expected
