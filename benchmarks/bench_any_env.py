"""LEOPARD from oracle preferences alone vs RL on the true reward, on envs beyond the paper's.

For Pendulum-v1 (SAC) and CartPole-v1 (PPO), as `leopard up --env ...` would set them up (fixed
horizon with absorbing early ends, RL Zoo hyperparameters), both arms run side by side in this
process for each seed under the same budget:

- LEOPARD: Algorithm 1 with the synthetic oracle's preferences only (the paper's
  Bernoulli(sigmoid(R_a - R_b)) teacher on the true reward, except that it answers "equal" when
  both fragments are worth exactly the same, as a person would with the page's Equal button,
  where the paper's teacher flips a coin; ``--coin-flip-ties`` gives the paper's teacher), no
  demonstrations;
- true reward: the same agent trained on the env's reward for the same steps.

"Final true return" is the mean true return of the episodes of the last phase (as the bench
runner reports). Printed per env: both means over seeds, their ratio LEOPARD / true, and, since
Pendulum's returns are negative, the ratio normalised by the random policy of the same seed,
``(R_leopard - R_random) / (R_true - R_random)`` (goal >= 0.8 on both envs).

Budget (small, documented; flags change it): 4 iterations; Pendulum-v1 20,000 rollout steps
(RL Zoo's SAC budget), CartPole-v1 100,000 (RL Zoo's PPO budget), 32 queries per iteration,
fragments of 32 steps; 4 seeds. Run: ``python benchmarks/bench_any_env.py [--seeds 4]
[--first-seed 0] [--envs Pendulum-v1,CartPole-v1] [--steps-scale 1.0] [--coin-flip-ties]``.
Seeds run one after another, each printed when done; on a loaded machine, processes of
``--seeds 1 --first-seed N`` finish sooner.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from dataclasses import dataclass

import numpy as np
import torch

from oracle.synthetic import SyntheticFeedback
from oracle.teacher import Teacher
from trainer.agent import agent_settings, make_agent
from trainer.config import LoopConfig
from trainer.envs.ref import EnvRef
from trainer.envs.resolve import resolve_env
from trainer.loop import LeopardLoop
from trainer.parts import build_loop_parts, seeded_vec_env
from trainer.rollout import RecordTrajectories, collect_trajectories
from trainer.types import Trajectory

BUDGETS = {"Pendulum-v1": 20_000, "CartPole-v1": 100_000}


@dataclass(frozen=True)
class Arms:
    random: float
    leopard: float
    true_reward: float


def mean_return(trajectories: list[Trajectory]) -> float:
    return float(np.mean([t.true_return for t in trajectories])) if trajectories else float("nan")


def leopard_arm(env: EnvRef, config: LoopConfig, teacher: Teacher) -> tuple[float, float]:
    """(random rollouts' mean, last iteration's mean) true return of LEOPARD from preferences."""
    source = SyntheticFeedback(rng=np.random.default_rng([config.seed, 1]), teacher=teacher)
    loop = LeopardLoop(
        config, source, build_loop_parts(env, config), rng=np.random.default_rng([config.seed, 0])
    )
    loop.start()
    random_return = mean_return(loop.new_trajectories)
    reports = [loop.iterate() for _ in range(config.iterations)]
    return random_return, reports[-1].agent_return_mean


def true_reward_arm(env: EnvRef, config: LoopConfig) -> float:
    """The last phase's mean true return of the agent trained on the true reward."""
    probe = env.make()
    n_envs = agent_settings(env.id, probe.action_space).n_envs
    probe.close()
    recorder = RecordTrajectories(
        seeded_vec_env(env, n_envs, config.seed, early_end=config.early_end)
    )
    steps = config.steps_per_iteration
    agent = make_agent(env.id, recorder, seed=config.seed, planned_timesteps=config.agent_timesteps)
    collect_trajectories(recorder, None, steps, rng=np.random.default_rng([config.seed, 0]))
    recorder.pop_completed()
    last: list[Trajectory] = []
    for _ in range(config.iterations):
        agent.learn(total_timesteps=steps, reset_num_timesteps=False)
        last = recorder.pop_completed()
    recorder.close()
    return mean_return(last)


def run_seed(
    env: EnvRef, seed: int, *, iterations: int, rollout_steps: int, teacher: Teacher
) -> Arms:
    torch.manual_seed(seed)
    config = LoopConfig(
        seed=seed,
        iterations=iterations,
        rollout_steps=rollout_steps,
        queries_per_iteration=32,
        fragment_length=min(32, env.horizon or 32),
    )
    probe = env.make()
    n_envs = agent_settings(env.id, probe.action_space).n_envs
    probe.close()
    if config.steps_per_iteration < n_envs * (env.horizon or 1):
        raise SystemExit(
            f"{env.id}: {config.steps_per_iteration} steps per phase complete no episode of "
            f"{env.horizon} steps in each of {n_envs} envs; raise --steps-scale"
        )
    random_return, leopard = leopard_arm(env, config, teacher)
    return Arms(random_return, leopard, true_reward_arm(env, config))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default=",".join(BUDGETS))
    parser.add_argument("--seeds", type=int, default=4)
    parser.add_argument(
        "--first-seed", type=int, default=0, help="run seeds first-seed .. first-seed + seeds - 1"
    )
    parser.add_argument("--iterations", type=int, default=4)
    parser.add_argument("--steps-scale", type=float, default=1.0, help="scale every budget")
    parser.add_argument(
        "--coin-flip-ties", action="store_true", help="the paper's teacher: a coin on exact ties"
    )
    args = parser.parse_args()
    teacher = Teacher(equal_ties=not args.coin_flip_ties)
    torch.set_num_threads(1)
    ties = "a coin flip (the paper's)" if args.coin_flip_ties else "'equal'"
    print(f"load average at start: {os.getloadavg()[0]:.1f}; exact ties answered {ties}")
    for env_id in args.envs.split(","):
        env = resolve_env(env_id)
        steps = int(BUDGETS[env_id] * args.steps_scale)
        started = time.monotonic()
        seeds = range(args.first_seed, args.first_seed + args.seeds)
        arms = []
        for seed in seeds:
            arms.append(
                run_seed(
                    env, seed, iterations=args.iterations, rollout_steps=steps, teacher=teacher
                )
            )
            a = arms[-1]
            print(
                f"{env_id} seed {seed} ({time.monotonic() - started:.0f} s): random "
                f"{a.random:.1f}, LEOPARD {a.leopard:.1f}, true {a.true_reward:.1f}",
                flush=True,
            )
        leopard = statistics.mean(a.leopard for a in arms)
        true = statistics.mean(a.true_reward for a in arms)
        normalised = statistics.mean(
            (a.leopard - a.random) / (a.true_reward - a.random) for a in arms
        )
        print(
            f"{env_id}: {steps} steps, {args.iterations} iterations, {args.seeds} seeds "
            f"({time.monotonic() - started:.0f} s): LEOPARD (preferences only) {leopard:.1f}, "
            f"true reward {true:.1f}, ratio {leopard / true:.2f}, "
            f"normalised by random {normalised:.2f}"
        )
        for seed, a in zip(seeds, arms, strict=True):
            print(
                f"  seed {seed}: random {a.random:.1f}, LEOPARD {a.leopard:.1f}, "
                f"true {a.true_reward:.1f}"
            )
    print(f"load average at end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
