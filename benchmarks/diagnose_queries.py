"""Why a CliffWalking preferences-only run ends at -250: one bench job, instrumented (issue 22).

Runs the same job `leopard bench` runs (`trainer.bench.job.job_loop`, with recording
subclasses of the loop and the oracle; the shipped code is not changed) and prints one row per
iteration:

- ``roll goal/fall``: of the rollouts the queries are drawn from (the previous phase: random
  rollouts for iteration 1), the fraction of episodes that reach the goal / fall off the cliff
  at least once, and their mean true return;
- ``pool goal``: the fraction of the candidate fragments (the pairs the selector scores; for an
  unscored strategy, the same number of pairs drawn uniformly with a separate generator) that
  contain a step onto the goal, and of the candidate pairs with at least one such fragment;
- ``asked goal``: the same two fractions for the pairs actually asked;
- ``ties``: asked pairs whose two fragments have the same shaped return (the oracle then
  answers by a coin flip: no information), and ``right``: strict answers that agree with the
  higher shaped return;
- ``dis asked/rest``: the ensemble's mean disagreement (variance of the members' P(a > b)) of
  the asked pairs and of the candidates not asked (before this iteration's reward training);
- ``r goal - best``: after reward training, the learnt reward of staying on the goal minus the
  best learnt reward of any other transition (> 0: the model ranks the goal first), and the
  transition it ranks first;
- ``agent goal/fall ret``: the agent's episodes while training this iteration (what the bench
  reports as its return), and ``greedy``: the deterministic policy's return and final cell.

The bench's own result for the same job should show the same returns (a check that the hooks
change nothing). ``--candidate-factor`` and ``--newest-fraction`` try other settings (TUNED,
not defaults). Example::

    PYTHONPATH=$PWD nice -n 5 .venv/bin/python benchmarks/diagnose_queries.py \\
        --method leopard-prefs-disagreement --seed 0 --json /tmp/diag.json
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import torch

from oracle.synthetic import SyntheticFeedback
from trainer.bench.job import job_loop, job_setup, seed_job
from trainer.bench.presets import get_preset
from trainer.bench.runner import Job
from trainer.envs.cliff_walking import GOAL_CELL, N_COLS, N_ROWS, START_CELL, transition
from trainer.envs.ref import EnvRef
from trainer.fragments import sample_fragment_pairs
from trainer.loop import LeopardLoop
from trainer.query_selection import (
    SCORED,
    Pair,
    disagreement_scores,
    preference_probabilities,
)
from trainer.types import DemonstrationSet, Fragment, Preference, Trajectory

ENV_ID = "leopard/CliffWalking-v0"
DISAGREEMENTS = ("disagreement_asked", "disagreement_rest", "disagreement_goal_candidates")


def reaches_goal(trajectory: Trajectory, start: int = 0, stop: int | None = None) -> bool:
    """Whether a step in ``start .. stop - 1`` ends on the goal."""
    cells = np.asarray(trajectory.observations)[start + 1 : (stop or trajectory.length) + 1]
    return bool((cells == GOAL_CELL).any())


def falls(trajectory: Trajectory) -> bool:
    """Whether the episode falls off the cliff (a -100 step) at least once."""
    return bool(trajectory.rewards is not None and (trajectory.rewards <= -100).any())


def episode_stats(episodes: Sequence[Trajectory]) -> dict[str, float]:
    n = max(len(episodes), 1)
    return {
        "episodes": len(episodes),
        "goal": sum(reaches_goal(t) for t in episodes) / n,
        "fall": sum(falls(t) for t in episodes) / n,
        "return": float(np.mean([t.true_return for t in episodes])) if episodes else float("nan"),
    }


def fragment_goal_fractions(
    pool: Sequence[Trajectory], pairs: Sequence[Pair]
) -> tuple[float, float]:
    """(fragments with a goal step, pairs with at least one) as fractions."""
    if not pairs:
        return float("nan"), float("nan")
    flags = [
        [reaches_goal(pool[f.trajectory_index], f.start, f.stop) for f in pair] for pair in pairs
    ]
    return float(np.mean(flags)), float(np.mean([any(p) for p in flags]))


def goal_fragments(pool: Sequence[Trajectory], length: int) -> list[Fragment]:
    """Every fragment of ``pool`` with a step onto the goal."""
    found = []
    for index, trajectory in enumerate(pool):
        on_goal = np.asarray(trajectory.observations)[1:] == GOAL_CELL
        for start in range(trajectory.length - length + 1):
            if on_goal[start : start + length].any():
                found.append(Fragment(index, start, length))
    return found


class RecordingFeedback(SyntheticFeedback):
    """The bench's oracle, recording each answer with both shaped returns.

    With ``goal_pairs`` > 0 (a diagnostic upper bound, not a strategy: it reads the ground
    truth), the last ``goal_pairs`` asked pairs are replaced by pairs of a goal-containing
    fragment of the pool and a uniformly drawn one, while the pool has any.
    """

    answers: list[tuple[float, float, str]]
    asked: list[Pair]
    goal_pairs: int = 0
    fragment_length: int = 16
    replaced: int = 0

    def preferences(
        self, trajectories: Sequence[Trajectory], pairs: Sequence[tuple[Fragment, Fragment]]
    ) -> list[Preference]:
        pairs = list(pairs)
        goals = goal_fragments(trajectories, self.fragment_length) if self.goal_pairs else []
        self.replaced = min(self.goal_pairs, len(pairs)) if goals else 0
        if self.replaced:
            draw = np.random.default_rng([len(trajectories), 7])
            lengths = [t.length for t in trajectories]
            others = sample_fragment_pairs(
                lengths, self.replaced, fragment_length=self.fragment_length, rng=draw
            )
            pairs[-self.replaced :] = [
                (goals[int(draw.integers(len(goals)))], other[0]) for other in others
            ]
        self.asked = pairs
        answered = super().preferences(trajectories, pairs)
        self.answers = [
            (
                self.fragment_return(trajectories[p.a.trajectory_index], p.a),
                self.fragment_return(trajectories[p.b.trajectory_index], p.b),
                p.choice,
            )
            for p in answered
        ]
        return answered


class DiagnosedLoop(LeopardLoop):
    """`LeopardLoop` that records what GetPreferences saw and chose; its random draws are
    those of the plain loop (the candidate pool is replayed from a saved generator state)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rows: list[dict[str, Any]] = []

    def _candidates(self, pool: list[Trajectory]) -> list[Pair]:
        config = self.config
        count = config.queries_per_iteration * config.candidate_factor
        lengths = [t.length for t in pool]
        if config.query_selection in SCORED:  # replay select_queries' own draw
            saved = dict(self.rng.bit_generator.state)
            pairs = sample_fragment_pairs(
                lengths, count, fragment_length=config.fragment_length, rng=self.rng
            )
            self.rng.bit_generator.state = saved
            return pairs
        other = np.random.default_rng([config.seed, 99, self.iteration])
        return sample_fragment_pairs(
            lengths, count, fragment_length=config.fragment_length, rng=other
        )

    def _ask_preferences(self) -> float | None:
        pool = self.state.pool + self.state.new_trajectories
        row: dict[str, Any] = {
            "iteration": self.iteration,
            "rollouts": episode_stats(self.state.new_trajectories),
        }
        candidates = self._candidates(pool)
        disagreement = super()._ask_preferences()
        assert isinstance(self.source, RecordingFeedback)
        asked = self.source.asked
        row["replaced_by_goal_pairs"] = self.source.replaced
        row["pool_goal_fragments"], row["pool_goal_pairs"] = fragment_goal_fractions(
            pool, candidates
        )
        row["asked_goal_fragments"], row["asked_goal_pairs"] = fragment_goal_fractions(pool, asked)
        row |= self._disagreements(pool, candidates, asked)
        answers = self.source.answers
        strict = [a for a in answers if a[2] != "equal"]
        row["answers"] = {
            "strict": len(strict),
            "equal": len(answers) - len(strict),
            "ties": sum(ra == rb for ra, rb, _ in answers),
            "right": sum((c == "a") == (ra > rb) for ra, rb, c in strict if ra != rb),
        }
        self.rows.append(row)
        return disagreement

    def _disagreements(
        self, pool: list[Trajectory], candidates: list[Pair], asked: list[Pair]
    ) -> dict[str, float | None]:
        """Mean disagreement of the asked pairs, of the candidates not asked and of the
        candidates with a goal step, by the model that chose them (before this iteration's
        reward training)."""
        model, beta = self.parts.reward_model, self.config.reward_training.beta_preferences
        if model.n_members < 2:
            return dict.fromkeys(DISAGREEMENTS)
        chosen = set(asked)
        rest = [p for p in candidates if p not in chosen]

        def mean(pairs: list[Pair]) -> float | None:
            if not pairs:
                return None
            probabilities = preference_probabilities(model, pool, pairs, beta=beta)
            return float(disagreement_scores(probabilities).mean())

        goal_pairs = [
            p
            for p in candidates
            if any(reaches_goal(pool[f.trajectory_index], f.start, f.stop) for f in p)
        ]
        return dict(zip(DISAGREEMENTS, (mean(asked), mean(rest), mean(goal_pairs)), strict=True))


def transition_table() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (cell, action, next cell) of the dynamics."""
    cells = [c for c in range(N_ROWS * N_COLS) if not (c // N_COLS == 3 and 0 < c % N_COLS < 11)]
    obs, act, nxt = [], [], []
    for cell in cells:
        for action in range(4):
            obs.append(cell)
            act.append(action)
            nxt.append(transition(cell, action)[0])
    return np.array(obs), np.array(act), np.array(nxt)


def reward_ranking(loop: LeopardLoop) -> dict[str, Any]:
    """The learnt reward of staying on the goal against the best other transition."""
    obs, act, nxt = transition_table()
    with torch.no_grad():
        rewards = (
            loop.parts.reward_model(
                torch.as_tensor(obs), torch.as_tensor(act), torch.as_tensor(nxt)
            )
            .cpu()
            .numpy()
        )
    on_goal = obs == GOAL_CELL
    best = int(np.argmax(np.where(on_goal, -np.inf, rewards)))
    return {
        "goal_stay": float(rewards[on_goal].mean()),
        "best_other": float(rewards[best]),
        "best_other_transition": (int(obs[best]), int(act[best]), int(nxt[best])),
        "enter_goal": float(rewards[(nxt == GOAL_CELL) & ~on_goal].max()),
    }


def greedy_episode(loop: LeopardLoop, horizon: int) -> dict[str, Any]:
    """The deterministic policy's true return and where it ends (no env or rng touched)."""
    cell, total, fell = START_CELL, 0.0, 0
    for _ in range(horizon):
        action, _ = loop.parts.agent.predict(np.array([cell]), deterministic=True)
        cell, reward, dropped = transition(cell, int(np.asarray(action).ravel()[0]))
        total, fell = total + reward, fell + dropped
    return {"return": total, "final_cell": cell, "falls": fell}


def diagnose(method: str, seed: int, *, goal_pairs: int = 0, **settings: Any) -> dict[str, Any]:
    """One job of the paper preset, as `leopard bench` runs it, with the rows above."""
    preset = get_preset(ENV_ID, "paper")
    job = Job(ENV_ID, method, seed, preset.budget, **preset.job_settings(EnvRef(ENV_ID)))
    seed_job(job)
    setup = job_setup(job)
    if setup.amounts.n_pos_demos or setup.amounts.n_neg_demos:
        raise SystemExit(f"{method} uses demonstrations; this diagnosis is for preferences only")
    if settings:
        setup = dataclasses.replace(setup, config=setup.config.model_copy(update=settings))
    loop = job_loop(job, setup, DemonstrationSet(), DiagnosedLoop, source_type=RecordingFeedback)
    source = cast(RecordingFeedback, loop.source)
    source.goal_pairs, source.fragment_length = goal_pairs, setup.config.fragment_length
    loop.start()
    returns = [float(np.mean([t.true_return for t in loop.new_trajectories]))]
    for _ in range(job.budget.iterations):
        report = loop.iterate()
        returns.append(report.agent_return_mean)
        row = loop.rows[-1]
        row["reward"] = reward_ranking(loop)
        row["agent"] = episode_stats(loop.new_trajectories)
        row["greedy"] = greedy_episode(loop, job.budget.horizon)
        print(format_row(row), flush=True)
    return {
        "method": method,
        "seed": seed,
        "settings": settings,
        "returns": returns,
        "rows": loop.rows,
    }


HEADER = (
    "it | roll goal fall   ret | pool goal frag/pair | asked goal frag/pair | ties right/strict"
    " | dis asked/rest/goal       | r goal-best (best s,a,s')"
    " | agent goal fall   ret | greedy ret cell"
)


def format_row(row: dict[str, Any]) -> str:
    roll, agent, ans, rew, greedy = (
        row["rollouts"],
        row["agent"],
        row["answers"],
        row["reward"],
        row["greedy"],
    )

    def num(value: float | None) -> str:
        return "   -   " if value is None else f"{value:.5f}"

    return (
        f"{row['iteration']:2d} | {roll['goal']:4.2f} {roll['fall']:4.2f} {roll['return']:6.0f}"
        f" | {row['pool_goal_fragments']:9.3f} {row['pool_goal_pairs']:5.3f}"
        f" | {row['asked_goal_fragments']:10.3f} {row['asked_goal_pairs']:5.3f}"
        f" | {ans['ties']:4d} {ans['right']:2d}/{ans['strict']:2d}"
        f"    | {num(row['disagreement_asked'])} {num(row['disagreement_rest'])}"
        f" {num(row['disagreement_goal_candidates'])}"
        f" | {rew['goal_stay'] - rew['best_other']:+7.3f} {rew['best_other_transition']!s:>14}"
        f"    | {agent['goal']:4.2f} {agent['fall']:4.2f} {agent['return']:6.0f}"
        f" | {greedy['return']:6.0f} {greedy['final_cell']:3d}"
    )


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--method", default="leopard-prefs-disagreement")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--candidate-factor", type=int, help="TUNED: candidate_factor")
    parser.add_argument("--newest-fraction", type=float, help="TUNED: newest_fraction")
    parser.add_argument(
        "--goal-pairs",
        type=int,
        default=0,
        help="DIAGNOSTIC upper bound: replace this many asked pairs per iteration by pairs "
        "with a goal-containing fragment of the pool (reads the ground truth)",
    )
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args(argv)
    settings = {
        name: value
        for name, value in (
            ("candidate_factor", args.candidate_factor),
            ("newest_fraction", args.newest_fraction),
        )
        if value is not None
    }
    tuned = settings | ({"goal_pairs": args.goal_pairs} if args.goal_pairs else {})
    print(f"{args.method} seed {args.seed} {tuned or '(bench settings)'}")
    print(HEADER, flush=True)
    result = diagnose(args.method, args.seed, goal_pairs=args.goal_pairs, **settings)
    print("returns", [round(r) for r in result["returns"]])
    if args.json:
        with open(args.json, "w") as handle:
            json.dump(result, handle, indent=1, default=str)


if __name__ == "__main__":
    main()
