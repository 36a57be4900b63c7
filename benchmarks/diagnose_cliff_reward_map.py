"""Where a CliffWalking bench job's learnt reward pays, and whether its agent could follow it.

Runs a `leopard bench` job (`trainer.bench.job.job_loop`, as `leopard bench` builds it) up to
its ``--iterations``-th reward model, then prints:

- the return, under the true reward, of the policy that is optimal for the learnt reward over
  the 250-step horizon (finite-horizon value iteration on the known grid): whether the reward
  itself leads to the goal;
- the learnt reward of each cell's best move, as the 4 x 12 grid (start bottom left, goal
  bottom right, the cliff between them);
- how often the agent pool visited each cell, and where the newest agent spent most steps;
- the learnt returns of the positive demonstrations against the newest agent trajectories, and
  ``beta`` times the smallest gap: the demonstration order's log-odds. Far above a few nats the
  order is satisfied and its gradient, ``1 - sigmoid(gap)``, is close to zero (LEOPARD's
  methods only: AILP has no order).

Example (``--method ailp`` for AILP's discriminator reward)::

    PYTHONPATH=$PWD .venv/bin/python benchmarks/diagnose_cliff_reward_map.py \\
        --seed 1 --iterations 2 --demos docs/results/cliffwalking-paper-literal/demos
"""

from __future__ import annotations

import argparse
import contextlib
import math

import numpy as np
import torch

from trainer.bench.job import generated_demonstrations, job_loop, job_setup, seed_job
from trainer.bench.methods import get_method
from trainer.bench.presets import get_preset
from trainer.bench.runner import Job
from trainer.config import parse_assignments
from trainer.envs.cliff_walking import GOAL_CELL, N_COLS, N_ROWS, START_CELL, transition
from trainer.envs.defaults import ENV_DEFAULTS
from trainer.envs.ref import EnvRef
from trainer.loop import LeopardLoop
from trainer.reward_net import RewardNet, TransitionBatch
from trainer.reward_wrapper import learnt_rewards
from trainer.types import Trajectory

ENV = "leopard/CliffWalking-v0"
CELLS = N_ROWS * N_COLS


class _EnoughRewardModels(Exception):
    """Ends the run once the wanted reward model is trained."""


def _grid_moves(absorbing_goal: bool) -> tuple[np.ndarray, np.ndarray]:
    """``[cells, actions]`` next cell and true reward of every move."""
    moves = np.array(
        [
            [transition(c, a, absorbing_goal=absorbing_goal)[:2] for a in range(4)]
            for c in range(CELLS)
        ]
    )
    return moves[..., 0].astype(np.int64), moves[..., 1]


def _learnt_move_rewards(model: RewardNet, next_cell: np.ndarray) -> np.ndarray:
    """``[cells, actions]`` learnt reward of every move, all in one forward pass."""
    cells, actions = np.indices(next_cell.shape)
    moves = [
        Trajectory(np.array([c, n]), np.array([a]))
        for c, a, n in zip(cells.ravel(), actions.ravel(), next_cell.ravel(), strict=True)
    ]
    with torch.no_grad():
        rewards = model.batch_rewards(TransitionBatch.from_trajectories(moves))
    return rewards.cpu().numpy().reshape(next_cell.shape)


def optimal_policy_true_return(
    learnt: np.ndarray, true: np.ndarray, next_cell: np.ndarray, horizon: int
) -> tuple[float, int]:
    """True return from the start, and steps on the goal, of the finite-horizon optimal policy
    of ``learnt`` (undiscounted)."""
    value, policies = np.zeros(CELLS), []
    for _ in range(horizon):
        q = learnt + value[next_cell]
        policies.append(q.argmax(axis=1))
        value = q.max(axis=1)
    cell, total, on_goal = START_CELL, 0.0, 0
    for policy in reversed(policies):  # the last computed is the first step's
        action = policy[cell]
        total += float(true[cell, action])
        cell = int(next_cell[cell, action])
        on_goal += cell == GOAL_CELL
    return total, on_goal


def _print_grid(title: str, values: np.ndarray, fmt: str) -> None:
    print(title)
    for row in values.reshape(N_ROWS, N_COLS):
        print(" ".join(format(x, fmt) for x in row))


def _visits(trajectories: list[Trajectory]) -> np.ndarray:
    counts = np.zeros(CELLS)
    for trajectory in trajectories:
        np.add.at(counts, np.asarray(trajectory.observations[1:]), 1)
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper-literal")
    parser.add_argument("--method", default="leopard-prefs-pos")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=1, help="reward models to train")
    parser.add_argument("--demos", required=True, help="the sweep's demonstration cache")
    parser.add_argument("--reward-training", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()

    preset = get_preset(ENV, args.preset)
    overrides = parse_assignments(args.reward_training, flag="--reward-training")
    settings = preset.job_settings(EnvRef(ENV), overrides)
    job = Job(ENV, args.method, args.seed, preset.budget, demos_dir=args.demos, **settings)
    seed_job(job)
    setup = job_setup(job)
    loop = job_loop(job, setup, generated_demonstrations(job, setup.amounts), LeopardLoop)
    trained = 0

    def stop_at_the_wanted_model(event: str, _loop: LeopardLoop) -> None:
        nonlocal trained
        if event == "reward_model":
            trained += 1
            if trained == args.iterations:
                raise _EnoughRewardModels

    loop.callback = stop_at_the_wanted_model
    loop.start()
    with contextlib.suppress(_EnoughRewardModels):
        for _ in range(args.iterations):
            loop.iterate()
    loop.parts.close()
    _report(loop, args, absorbing_goal=bool(dict(job.env_kwargs).get("absorbing_goal", True)))


def _report(loop: LeopardLoop, args: argparse.Namespace, *, absorbing_goal: bool) -> None:
    model = loop.parts.reward_model
    next_cell, true = _grid_moves(absorbing_goal)
    learnt = _learnt_move_rewards(model, next_cell)
    horizon = ENV_DEFAULTS[ENV].horizon
    total, on_goal = optimal_policy_true_return(learnt, true, next_cell, horizon=horizon)
    print(f"{args.method} seed {args.seed}, reward model {args.iterations}, {args.reward_training}")
    print(f"optimal policy of the learnt reward: true return {total:.0f}, {on_goal} steps on goal")
    _print_grid("learnt reward of each cell's best move:", learnt.max(axis=1), "6.2f")
    newest = loop.newest_rollouts()
    _print_grid("agent pool's visits per cell, thousands:", _visits(loop.pool) / 1000, "6.1f")
    newest_visits = _visits(newest)
    busiest = int(newest_visits.argmax())
    share = newest_visits[busiest] / max(1, sum(len(t.actions) for t in newest))
    print(f"newest agent: {share:.0%} of its steps on cell {busiest} {divmod(busiest, N_COLS)}")
    positives = loop.source.demonstrations().positives
    if get_method(args.method).loss == "leopard" and positives and newest:
        beta = loop.config.reward_training.beta_demonstrations
        demo = [float(learnt_rewards(model, t).sum()) for t in positives]
        agent = [float(learnt_rewards(model, t).sum()) for t in newest]
        gap = beta * (min(demo) - max(agent))
        print(
            f"learnt returns: demos {min(demo):.1f}..{max(demo):.1f}, newest agent "
            f"{min(agent):.1f}..{max(agent):.1f}; beta x smallest gap {gap:.1f} nats, "
            f"order gradient 1 - sigmoid = {1 - 1 / (1 + math.exp(-gap)):.2g}"
        )


if __name__ == "__main__":
    main()
