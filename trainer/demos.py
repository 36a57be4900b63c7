"""Demonstrations from agents trained on the true reward, as in the paper (Appendix B.2.2).

Several agents are trained on the ground-truth reward (its negation for negative
demonstrations); the best ``n_selected`` (by the mean signed true return of their last training
episodes) are kept. Their training episodes are listed from the latest attempt to the first,
interleaving the agents with the best agent first; the first ``n`` of that list are the
demonstrations, ranked by true return (ties share a tier).

On disk, under an output directory ``DIR``:

- ``DIR/.cache/<Env-vN>-<polarity>-seed<S>/``: the ordered pool of each (env, polarity, seed)
  and ``pool.json`` (settings, agent scores), so a second call is instant;
- ``DIR/<Env-vN>-<polarity>/``: the latest selection: ``demo-000.npz`` ... in the npz format the
  server accepts (checked against `trainer.envs.array_spec`) and ``ranking.json``:
  ``{"env": {"id", "kwargs"}, "polarity", "seed", "files": [...], "returns": [...],
  "tiers": [[file, ...], ...]}``
  with tiers best first.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Literal

import numpy as np

from server.arrays import decode_npz, encode_npz, validate_trajectory
from trainer.config import PositiveInt, parse_config
from trainer.envs import array_spec, env_defaults
from trainer.envs.defaults import DemoDefaults
from trainer.envs.ref import EnvRef
from trainer.types import Trajectory

Polarity = Literal["positive", "negative"]
RANKING_FILE = "ranking.json"
POOL_FILE = "pool.json"


class DemoConfig(DemoDefaults):
    """How demonstrations are generated: an env's demonstrator table (`DemoDefaults`), and
    ``n_workers``, the agents trained at once in separate processes (1: in this process;
    parallelism does not change the result)."""

    n_workers: PositiveInt = 1

    @classmethod
    def paper(cls, env: EnvRef, polarity: Polarity, **overrides: Any) -> DemoConfig:
        """The per-env table's settings (`trainer.envs.defaults`), with ``overrides``; for an
        env beyond the paper's, `generic_demo_defaults`."""
        if env.is_generic:
            defaults = generic_demo_defaults(env)
        else:
            defaults = env_defaults(env.id).demo(polarity)
        settings = defaults.model_dump() | overrides
        return parse_config(cls, settings, where=f"demonstrators of {env.id}")


GENERIC_DEMO_STEPS = 100_000  # per demonstrator, when RL Zoo gives no budget for the env


def generic_demo_defaults(env: EnvRef) -> DemoDefaults:
    """Demonstrators of an env beyond the paper's: the best 2 of 3 agents, each trained for the
    zoo's budget of the env (else `GENERIC_DEMO_STEPS`); ``--training-steps`` overrides it."""
    from trainer.zoo import zoo_entry

    probe = env.make()
    try:
        steps = zoo_entry(env.id, probe.action_space).n_timesteps
    finally:
        probe.close()
    return DemoDefaults(n_selected=2, n_agents=3, training_steps=steps or GENERIC_DEMO_STEPS)


@dataclass(frozen=True)
class AgentRun:
    """One trained demonstrator: its score and its latest training episodes, latest first."""

    seed: int
    score: float
    latest: tuple[Trajectory, ...]


@dataclass(frozen=True)
class DemoSet:
    """A written selection of demonstrations.

    Attributes:
        env: the env they were made in.
        polarity: "positive" or "negative".
        paths: the npz files, in the paper's order (best agent's latest attempt first).
        returns: true return of each file.
        tiers: indices into ``paths``, best tier first; equal returns share a tier.
    """

    env: EnvRef
    polarity: Polarity
    paths: tuple[Path, ...]
    returns: tuple[float, ...]
    tiers: tuple[tuple[int, ...], ...]

    def arrays(self, index: int) -> dict[str, np.ndarray]:
        """The arrays of demonstration ``index``."""
        return decode_npz(self.paths[index].read_bytes())


def _sign(polarity: Polarity) -> float:
    if polarity not in ("positive", "negative"):
        raise ValueError(f"polarity must be 'positive' or 'negative', got {polarity!r}")
    return 1.0 if polarity == "positive" else -1.0


def interleave_latest_first(runs: Sequence[AgentRun]) -> list[Trajectory]:
    """The paper's order: round robin over the agents, best first, each latest attempt first."""
    ranked = sorted(runs, key=lambda run: run.score, reverse=True)
    longest = max((len(run.latest) for run in ranked), default=0)
    return [run.latest[k] for k in range(longest) for run in ranked if k < len(run.latest)]


def rank_by_return(returns: Sequence[float]) -> tuple[tuple[int, ...], ...]:
    """Tiers of indices, highest return first; exactly equal returns share a tier."""
    tiers: dict[float, list[int]] = {}
    for index in sorted(range(len(returns)), key=lambda i: -returns[i]):
        tiers.setdefault(returns[index], []).append(index)
    return tuple(tuple(tier) for tier in tiers.values())


def _agent_seeds(seed: int, n_agents: int) -> list[int]:
    state = np.random.SeedSequence(seed).generate_state(n_agents)
    return [int(s) for s in state]


def generate_pool(
    env: EnvRef, polarity: Polarity, *, seed: int, config: DemoConfig
) -> tuple[list[Trajectory], list[AgentRun]]:
    """Train ``config.n_agents`` agents and order the selected ones' episodes.

    Returns:
        The ordered pool and every agent's run (best first).
    """
    jobs: list[dict[str, Any]] = [
        dict(
            env=env,
            polarity=polarity,
            seed=agent_seed,
            training_steps=config.training_steps,
            keep=config.keep_per_agent,
            score_episodes=config.score_episodes,
            agent=dict(config.agent),
        )
        for agent_seed in _agent_seeds(seed, config.n_agents)
    ]
    from trainer.demo_agents import train_demonstrator, train_in_worker

    if config.n_workers == 1:
        runs = [train_demonstrator(**job) for job in jobs]
    else:
        # spawn: a fresh interpreter per worker, never a fork of a process holding torch threads
        context = get_context("spawn")
        with ProcessPoolExecutor(config.n_workers, mp_context=context) as executor:
            futures = [executor.submit(train_in_worker, **job) for job in jobs]
            runs = [future.result() for future in futures]
    runs.sort(key=lambda run: run.score, reverse=True)
    return select_pool(runs, config.n_selected, config.return_range), runs


def select_pool(
    runs: Sequence[AgentRun], n_selected: int, return_range: tuple[float, float] | None = None
) -> list[Trajectory]:
    """The best ``n_selected`` agents' episodes in the paper's order, keeping only those whose
    true return lies in ``return_range`` when one is given (demonstrations of a set quality)."""
    best = sorted(runs, key=lambda run: run.score, reverse=True)[:n_selected]
    pool = interleave_latest_first(best)
    if return_range is None:
        return pool
    low, high = return_range
    return [t for t in pool if low <= t.true_return <= high]


def _write_atomically(directory: Path, files: dict[str, bytes]) -> None:
    """Replace ``directory`` by one holding ``files``; a crash leaves no half-written set."""
    staging = directory.with_name(f"{directory.name}.partial-{os.getpid()}")
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir(parents=True)
    for name, data in files.items():
        (staging / name).write_bytes(data)
    shutil.rmtree(directory, ignore_errors=True)
    staging.rename(directory)


def _cached_pool(directory: Path, key: dict[str, Any]) -> list[Trajectory] | None:
    manifest = directory / POOL_FILE
    if not manifest.exists():
        return None
    content = json.loads(manifest.read_text())
    if content.get("key") != key:
        return None  # made with other settings: regenerate
    return [
        Trajectory.from_arrays(decode_npz((directory / name).read_bytes()))
        for name in content["files"]
    ]


def load_or_generate_pool(
    env: EnvRef, polarity: Polarity, out_dir: Path, *, seed: int, config: DemoConfig
) -> list[Trajectory]:
    """The ordered pool for (env, polarity, seed) from the cache, generating it if missing."""
    # Parallelism does not change the result; unset options leave the key as it was before they
    # existed, so caches made then stay valid.
    settings = config.model_dump(exclude={"n_workers"}, exclude_none=True)
    key = {"env": env.to_dict(), "polarity": polarity, "seed": seed, **settings}
    key = json.loads(json.dumps(key))  # as it reads back from pool.json
    # Settings are part of the name, so pools made with other settings never replace this one.
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:8]
    directory = out_dir / ".cache" / f"{env.key}-{polarity}-seed{seed}-{digest}"
    cached = _cached_pool(directory, key)
    if cached is not None:
        return cached
    pool, runs = generate_pool(env, polarity, seed=seed, config=config)
    spec = array_spec(env)
    files = {
        f"pool-{i:03d}.npz": encode_npz(validate_trajectory(t.to_arrays(), spec))
        for i, t in enumerate(pool)
    }
    manifest = {
        "key": key,
        "files": list(files),
        "agent_scores": [{"seed": run.seed, "score": run.score} for run in runs],
    }
    _write_atomically(directory, {**files, POOL_FILE: json.dumps(manifest, indent=1).encode()})
    return pool


def make_demonstrations(
    env: EnvRef,
    polarity: Polarity,
    n: int,
    out_dir: str | Path,
    *,
    seed: int = 0,
    config: DemoConfig | None = None,
) -> DemoSet:
    """Write the first ``n`` demonstrations of (env, polarity, seed) and their ranking.

    Args:
        env: the env to demonstrate in.
        polarity: "positive" (trained on the true reward) or "negative" (on its negation).
        n: demonstrations wanted; at most ``n_selected * keep_per_agent``.
        out_dir: the output directory ``DIR`` (layout in the module docstring).
        seed: seeds every agent and environment; part of the cache key.
        config: generation settings (default: `DemoConfig.paper`).

    Returns:
        The written selection.
    """
    _sign(polarity)
    config = config or DemoConfig.paper(env, polarity)
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    out = Path(out_dir)
    pool = load_or_generate_pool(env, polarity, out, seed=seed, config=config)
    if n > len(pool):
        raise ValueError(
            f"asked for {n} demonstrations but the pool holds {len(pool)} "
            f"({config.n_selected} agents x up to {config.keep_per_agent} episodes)"
        )
    chosen = pool[:n]
    names = [f"demo-{i:03d}.npz" for i in range(n)]
    returns = [t.true_return for t in chosen]
    tiers = rank_by_return(returns)
    ranking = {
        "env": env.to_dict(),
        "polarity": polarity,
        "seed": seed,
        "files": names,
        "returns": returns,
        "tiers": [[names[i] for i in tier] for tier in tiers],
    }
    directory = out / f"{env.key}-{polarity}"
    files = {name: encode_npz(t.to_arrays()) for name, t in zip(names, chosen, strict=True)}
    _write_atomically(directory, {**files, RANKING_FILE: json.dumps(ranking, indent=1).encode()})
    return read_demo_set(directory)


def read_demo_set(directory: str | Path) -> DemoSet:
    """Read a selection written by `make_demonstrations` (its ``ranking.json`` and files)."""
    directory = Path(directory)
    ranking_path = directory / RANKING_FILE
    if not ranking_path.exists():
        raise ValueError(f"{directory} holds no {RANKING_FILE}; not a demonstration set")
    ranking = json.loads(ranking_path.read_text())
    names = list(ranking["files"])
    index = {name: i for i, name in enumerate(names)}
    return DemoSet(
        env=EnvRef.from_dict(ranking["env"]),
        polarity=ranking["polarity"],
        paths=tuple(directory / name for name in names),
        returns=tuple(float(r) for r in ranking["returns"]),
        tiers=tuple(tuple(index[name] for name in tier) for tier in ranking["tiers"]),
    )


def find_demo_sets(out_dir: str | Path, env: EnvRef | None = None) -> list[DemoSet]:
    """Every selection under ``out_dir`` (optionally of one env), positive first."""
    sets = [read_demo_set(p.parent) for p in sorted(Path(out_dir).glob(f"*/{RANKING_FILE}"))]
    chosen = [s for s in sets if env is None or s.env == env]
    return sorted(chosen, key=lambda s: (s.env.key, s.polarity != "positive"))
