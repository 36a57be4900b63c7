"""Cost of the reward-model ensemble: reward training with K = 1 against K members, side by side.

Both arms, in the same process, fit the same CliffWalking dataset (48 cells one-hot, 4
actions, trajectories of 250 steps, fragments of 16) of the size the paper's last iteration
sees: an agent pool of 8 iterations (904 trajectories of the random policy, rolled out in the
real env), 128 random preferences between their fragments and 2 of them as positive
demonstrations, with the bench's CliffWalking reward-training settings. Each repeat trains a
fresh copy of the same initial model from the same batches' seed, both arms interleaved so they
see the same machine load.

Printed per arm: the median CPU time of one fit (`trainer.reward_training.train_reward_model`,
the stopping rule included, i.e. one iteration's TrainRewardModel), its steps, and the CPU time
per gradient step; then the ratios ensemble / single: as deployed (the single model's dense
forward pass against the ensemble's pass over distinct transitions; goal <= 2 per iteration),
and like for like with both passes dense (what Box observation spaces pay) and both over
distinct transitions. The members run in one batched forward pass
(`trainer.reward_net.EnsembleLinear`), not K loops.
Run: ``python benchmarks/bench_ensemble.py [--members 5] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import time

import gymnasium as gym
import numpy as np
import torch

import trainer.envs  # noqa: F401  (registers the leopard ids)
from trainer.bench.presets import bench_reward_training
from trainer.config import RewardNetConfig, RewardTrainingConfig
from trainer.dataset import FeedbackDataset
from trainer.envs.ref import EnvRef
from trainer.parts import seeded_vec_env
from trainer.reward_net import RewardNet
from trainer.reward_training import train_reward_model
from trainer.rollout import collect_trajectories
from trainer.types import Fragment, Preference

CLIFF = "leopard/CliffWalking-v0"
CELLS, ACTIONS, HORIZON, FRAGMENT = 48, 4, 250, 16


def make_dataset(
    *, n_agent: int, n_preferences: int, n_positive: int, rng: np.random.Generator
) -> FeedbackDataset:
    """Random-policy CliffWalking episodes and random preferences between their fragments."""
    venv = seeded_vec_env(EnvRef(CLIFF), 8, 0)
    agent = tuple(collect_trajectories(venv, None, n_agent * HORIZON, rng=rng)[:n_agent])
    owners = rng.integers(0, n_agent, size=(n_preferences, 2))
    starts = rng.integers(0, HORIZON - FRAGMENT + 1, size=(n_preferences, 2))
    preferences = tuple(
        Preference(
            Fragment(int(owners[k, 0]), int(starts[k, 0]), FRAGMENT),
            Fragment(int(owners[k, 1]), int(starts[k, 1]), FRAGMENT),
            "a" if rng.random() < 0.5 else "b",
        )
        for k in range(n_preferences)
    )
    positives = agent[:n_positive]
    return FeedbackDataset(agent=agent, preferences=preferences, positives=positives)


def time_fit(
    model: RewardNet, dataset: FeedbackDataset, config: RewardTrainingConfig, seed: int
) -> tuple[float, int]:
    """CPU seconds of one fit of a copy of ``model`` and its number of steps.

    CPU time rather than wall time: the machine is shared, and waiting for a core is not a
    cost of either arm (torch runs on the configured number of threads, 1 by default).
    """
    fitted = copy.deepcopy(model)
    start = time.process_time()
    result = train_reward_model(fitted, dataset, rng=np.random.default_rng(seed), config=config)
    return time.process_time() - start, result.steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--members", type=int, default=5, help="K of the ensemble arm")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    dataset = make_dataset(n_agent=904, n_preferences=128, n_positive=2, rng=rng)
    config = bench_reward_training(CLIFF, {})
    spaces = (gym.spaces.Discrete(CELLS), gym.spaces.Discrete(ACTIONS))
    single = RewardNet(*spaces)
    ensemble = RewardNet(*spaces, RewardNetConfig(ensemble_size=args.members))
    arms = {"single (K=1)": single, f"ensemble (K={args.members})": ensemble}
    # The same two with the other forward pass: the ensemble's dense pass is what an env with
    # Box observations pays; the single model with distinct transitions shows the saving.
    dense, distinct = copy.deepcopy(ensemble), copy.deepcopy(single)
    dense.distinct_transitions, distinct.distinct_transitions = False, True
    arms |= {"single, distinct": distinct, f"ensemble (K={args.members}), dense": dense}
    fits: dict[str, list[float]] = {name: [] for name in arms}
    steps: dict[str, list[int]] = {name: [] for name in arms}
    for model in arms.values():  # warm-up
        time_fit(model, dataset, config, seed=0)
    for repeat in range(args.repeats):
        for name, model in arms.items():
            seconds, taken = time_fit(model, dataset, config, seed=repeat)
            fits[name].append(seconds)
            steps[name].append(taken)
    print(
        f"CliffWalking dimensions: {len(dataset.agent)} agent trajectories x {HORIZON} steps, "
        f"{len(dataset.preferences)} preferences of {FRAGMENT}, {len(dataset.positives)} "
        f"positive demos; torch threads {torch.get_num_threads()}, {args.repeats} repeats"
    )
    per_step: dict[str, float] = {}
    per_fit: dict[str, float] = {}
    for name in arms:
        per_fit[name] = statistics.median(fits[name])
        per_step[name] = statistics.median(
            f / s for f, s in zip(fits[name], steps[name], strict=True)
        )
        print(
            f"  {name:22s}: {per_fit[name] * 1e3:8.1f} CPU ms per iteration's fit "
            f"(median; steps {min(steps[name])}-{max(steps[name])}), "
            f"{per_step[name] * 1e3:6.1f} CPU ms per step"
        )
    names = list(arms)
    for label, (base, ours) in {
        "as deployed (goal <= 2)": (names[0], names[1]),
        "both dense": (names[0], names[3]),
        "both distinct": (names[2], names[1]),
    }.items():
        print(
            f"  ratio ensemble/single, {label:24s}: {per_fit[ours] / per_fit[base]:5.2f} per "
            f"iteration, {per_step[ours] / per_step[base]:5.2f} per step"
        )


if __name__ == "__main__":
    main()
