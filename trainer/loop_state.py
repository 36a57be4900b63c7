"""The state of a LEOPARD loop between two events, and its files in a checkpoint directory.

Everything `trainer.loop.LeopardLoop` changes as it runs, apart from the models that
`trainer.parts.LoopParts` saves: the iteration, the agent trajectory pool, the newest rollouts,
the preferences, the Generator's state and, when agent training was stopped part way, that
agent phase. On disk (``save``/``load``)::

    loop.json          iteration, Generator state, preferences, agent phase, trajectory lists
    trajectories/      one npz per trajectory, named by a digest of its arrays

A trajectory a previous checkpoint already holds is hard-linked from there rather than written
again: the pool only grows, so checkpoints would otherwise cost quadratic disk traffic.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from server.arrays import decode_npz, encode_npz
from trainer.reward_training import RewardTrainingResult
from trainer.types import Fragment, Preference, Trajectory

STATE_FILE = "loop.json"
TRAJECTORIES_DIR = "trajectories"


@dataclass
class AgentPhase:
    """An iteration whose reward model is trained and whose agent is (still) training.

    Attributes:
        target_timesteps: the agent's ``num_timesteps`` at which the phase ends.
        reward_training: what this iteration's reward-model training did.
        feedback_counts: the feedback totals it trained on (for the report).
        episodes: episodes completed by the agent so far in this phase.
        query_disagreement: the ensemble's mean disagreement over this iteration's candidate
            queries (`trainer.query_selection`); None for a single model.
        reward_scale: the factor on the learnt reward the agent is paid in this phase
            (`LoopConfig.agent_reward_std`; 1: the learnt reward as it is).
    """

    target_timesteps: int
    reward_training: RewardTrainingResult
    feedback_counts: dict[str, int]
    episodes: list[Trajectory] = field(default_factory=list)
    query_disagreement: float | None = None
    reward_scale: float = 1.0


@dataclass
class LoopState:
    """Everything a loop changes as it runs, apart from its models.

    Attributes:
        started: the random rollouts are done.
        iteration: the current iteration (0 before the first starts).
        pool: ``D_agent``, oldest first.
        pool_iterations: the iteration each pool trajectory was collected in (0: random).
        new_trajectories: the latest phase's rollouts (``D_new-trajectories``).
        preferences: every answer so far; fragments index into ``pool``.
        rng_state: the loop Generator's ``bit_generator.state``.
        agent_phase: the iteration's agent training, while it is in progress.
    """

    started: bool = False
    iteration: int = 0
    pool: list[Trajectory] = field(default_factory=list)
    pool_iterations: list[int] = field(default_factory=list)
    new_trajectories: list[Trajectory] = field(default_factory=list)
    preferences: list[Preference] = field(default_factory=list)
    rng_state: dict[str, Any] = field(default_factory=dict)
    agent_phase: AgentPhase | None = None

    def copy(self, **changes: Any) -> LoopState:
        """A copy whose lists can change without changing this state's."""
        phase = self.agent_phase
        if phase is not None:
            phase = dataclasses.replace(phase, episodes=list(phase.episodes))
        copied = dataclasses.replace(
            self,
            pool=list(self.pool),
            pool_iterations=list(self.pool_iterations),
            new_trajectories=list(self.new_trajectories),
            preferences=list(self.preferences),
            agent_phase=phase,
        )
        return dataclasses.replace(copied, **changes)

    def save(self, directory: Path, *, previous: Path | None = None) -> None:
        """Write the state into ``directory``, hard-linking trajectories found in ``previous``
        (an earlier checkpoint directory written by this method)."""
        store = _TrajectoryStore(directory / TRAJECTORIES_DIR, previous)
        phase = self.agent_phase
        scalars: dict[str, Any] = {
            "started": self.started,
            "iteration": self.iteration,
            "rng_state": self.rng_state,
            "pool": store.put_all(self.pool),
            "pool_iterations": self.pool_iterations,
            "new_trajectories": store.put_all(self.new_trajectories),
            "preferences": [_preference_record(p) for p in self.preferences],
            "agent_phase": None
            if phase is None
            else {
                "target_timesteps": phase.target_timesteps,
                "reward_training": dataclasses.asdict(phase.reward_training),
                "feedback_counts": phase.feedback_counts,
                "episodes": store.put_all(phase.episodes),
                "query_disagreement": phase.query_disagreement,
                "reward_scale": phase.reward_scale,
            },
        }
        (directory / STATE_FILE).write_text(json.dumps(scalars, default=_json_int))

    @classmethod
    def load(cls, directory: Path) -> LoopState:
        """Inverse of `save`."""
        scalars = json.loads((directory / STATE_FILE).read_text())
        store = _TrajectoryStore(directory / TRAJECTORIES_DIR)
        phase = scalars["agent_phase"]
        return cls(
            started=scalars["started"],
            iteration=scalars["iteration"],
            pool=store.get_all(scalars["pool"]),
            pool_iterations=scalars["pool_iterations"],
            new_trajectories=store.get_all(scalars["new_trajectories"]),
            preferences=[_preference_from(record) for record in scalars["preferences"]],
            rng_state=scalars["rng_state"],
            agent_phase=None
            if phase is None
            else AgentPhase(
                target_timesteps=phase["target_timesteps"],
                reward_training=_training_from(phase["reward_training"]),
                feedback_counts=phase["feedback_counts"],
                episodes=store.get_all(phase["episodes"]),
                query_disagreement=phase.get("query_disagreement"),
                reward_scale=phase.get("reward_scale", 1.0),
            ),
        )


def trajectory_digest(trajectory: Trajectory) -> str:
    """A name for the trajectory's content: equal arrays, equal digest."""
    digest = hashlib.blake2b(digest_size=16)
    for key, array in sorted(trajectory.to_arrays().items()):
        array = np.ascontiguousarray(array)
        digest.update(f"{key}:{array.dtype.str}:{array.shape};".encode())
        digest.update(array.data)
    return digest.hexdigest()


class _TrajectoryStore:
    """npz files named by digest, written once per checkpoint directory."""

    def __init__(self, directory: Path, previous: Path | None = None) -> None:
        self.directory = directory
        self.previous = None if previous is None else previous / TRAJECTORIES_DIR

    def put_all(self, trajectories: list[Trajectory]) -> list[str]:
        self.directory.mkdir(exist_ok=True)
        return [self._put(t) for t in trajectories]

    def _put(self, trajectory: Trajectory) -> str:
        name = trajectory_digest(trajectory)
        path = self.directory / f"{name}.npz"
        earlier = None if self.previous is None else self.previous / path.name
        if not path.exists():
            if earlier is not None and earlier.exists():
                os.link(earlier, path)
            else:
                path.write_bytes(encode_npz(trajectory.to_arrays()))
        return name

    def get_all(self, names: list[str]) -> list[Trajectory]:
        return [
            Trajectory.from_arrays(decode_npz((self.directory / f"{n}.npz").read_bytes()))
            for n in names
        ]


def _preference_record(preference: Preference) -> list[Any]:
    a, b = preference.a, preference.b
    return [
        [a.trajectory_index, a.start, a.length],
        [b.trajectory_index, b.start, b.length],
        preference.choice,
    ]


def _preference_from(record: list[Any]) -> Preference:
    a, b, choice = record
    return Preference(Fragment(*a), Fragment(*b), choice)


def _training_from(record: dict[str, Any]) -> RewardTrainingResult:
    return RewardTrainingResult(
        losses=tuple(record["losses"]),
        stop_reason=record["stop_reason"],
        max_steps=record["max_steps"],
    )


def _json_int(value: Any) -> Any:
    # Some bit generators keep numpy integers in their state.
    if isinstance(value, np.integer):
        return int(value)
    raise TypeError(f"cannot serialise {type(value).__name__} into a checkpoint")
