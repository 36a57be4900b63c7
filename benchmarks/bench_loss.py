"""Cost of the RRPO loss against plain regression through the same reward MLP.

Both arms, in the same process, on the same 256 trajectories x 1000 steps of HalfCheetah
dimensions (obs 17, act 6), with the default reward net over (s, a, s'):

- baseline: per-transition rewards, MSE against fixed targets, backward;
- RRPO: per-transition rewards, summed into trajectory returns, the NLL of one demonstration
  order (8 negatives < 240 agent trajectories < 8 positives, positives totally ranked) plus
  256 preference orders between the trajectories, backward.

Prints the median CPU time of each and their ratio (goal <= 1.2). Then it measures the memory the
RRPO part allocates (everything after the per-transition rewards: returns, masks, logsumexp,
their backward) for growing numbers of trajectories and of steps per trajectory, to show it
grows with trajectories squared, and only linearly (the [N] gradient of the rewards) with
transitions. Run: ``python benchmarks/bench_loss.py [--repeats 7]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import numpy as np
import torch

from trainer.reward_net import RewardNet, TransitionBatch, segment_returns
from trainer.rrpo import (
    PartialOrder,
    demonstration_orders,
    preference_orders,
    rrpo_nll,
    stack_orders,
)
from trainer.types import Ranking, Trajectory

OBS_DIM, ACT_DIM = 17, 6


def make_batch(n_trajectories: int, steps: int, rng: np.random.Generator) -> TransitionBatch:
    """Random trajectories of HalfCheetah dimensions as one transition batch."""
    trajectories = [
        Trajectory(
            rng.normal(size=(steps + 1, OBS_DIM)).astype(np.float32),
            rng.uniform(-1, 1, size=(steps, ACT_DIM)).astype(np.float32),
        )
        for _ in range(n_trajectories)
    ]
    return TransitionBatch.from_trajectories(trajectories)


def make_orders(n: int, rng: np.random.Generator) -> list[PartialOrder]:
    """One demonstration order (n/32 positives and negatives) and n random preferences."""
    k = max(1, n // 32)
    demos = demonstration_orders(
        positive=list(range(k)),
        negative=list(range(k, 2 * k)),
        agent=list(range(2 * k, n)),
        positive_ranking=Ranking(tuple((i,) for i in range(k))),
    )
    pairs = [(int(a), int(b)) for a, b in rng.integers(2 * k, n, size=(n, 2)) if a != b]
    return demos + preference_orders(pairs)


def time_step(model: RewardNet, batch: TransitionBatch, loss_of_rewards) -> float:
    """CPU seconds of this process for one forward + loss + backward.

    CPU time rather than wall time: the machine is shared, and waiting for a core is not a
    cost of either loss (torch runs on the configured number of threads, 1 by default).
    """
    model.zero_grad()
    start = time.process_time()
    loss_of_rewards(model.batch_rewards(batch)).backward()
    return time.process_time() - start


def compare_time(repeats: int, rng: np.random.Generator) -> None:
    batch = make_batch(256, 1000, rng)
    model = RewardNet(
        gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,)), gym.spaces.Box(-1, 1, (ACT_DIM,))
    )
    targets = torch.randn(len(batch.segment))
    groups = stack_orders(make_orders(256, rng), 256)  # built once per batch in training too

    def mse(rewards: torch.Tensor) -> torch.Tensor:
        return torch.mean((rewards - targets) ** 2)

    def rrpo(rewards: torch.Tensor) -> torch.Tensor:
        return rrpo_nll(segment_returns(rewards, batch), groups)

    times: dict[str, list[float]] = {"mse": [], "rrpo": []}
    time_step(model, batch, mse)  # warm-up
    time_step(model, batch, rrpo)
    for _ in range(repeats):  # interleaved so both arms see the same machine load
        times["mse"].append(time_step(model, batch, mse))
        times["rrpo"].append(time_step(model, batch, rrpo))
    base, ours = statistics.median(times["mse"]), statistics.median(times["rrpo"])
    print(f"256 trajectories x 1000 steps, torch threads {torch.get_num_threads()}")
    print(f"  MSE regression : {base * 1e3:8.1f} CPU ms (median of {repeats})")
    print(f"  RRPO loss      : {ours * 1e3:8.1f} CPU ms")
    print(f"  ratio RRPO/MSE : {ours / base:8.3f}   (goal <= 1.2)")


def rrpo_part_bytes(n: int, steps: int, rng: np.random.Generator) -> int:
    """Bytes the RRPO part keeps for its backward pass, after the per-transition rewards.

    Counted with autograd's saved-tensor hooks: every tensor saved between the forward and
    the backward pass (what sets the loss's peak memory), including the order masks.
    """
    lengths = torch.full((n,), steps)
    segment = torch.repeat_interleave(torch.arange(n), lengths)
    holder = TransitionBatch(
        obs=torch.zeros(n * steps, 0),
        act=torch.zeros(n * steps, 0),
        next_obs=torch.zeros(n * steps, 0),
        segment=segment,
        lengths=lengths,
    )
    groups = stack_orders(make_orders(n, rng), n)
    rewards = torch.randn(n * steps, requires_grad=True)
    saved: dict[int, int] = {}

    def pack(tensor: torch.Tensor) -> torch.Tensor:
        # Keyed by storage so a tensor saved by several operations counts once.
        storage = tensor.untyped_storage()
        saved[storage.data_ptr()] = storage.nbytes()
        return tensor

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda tensor: tensor):
        loss = rrpo_nll(segment_returns(rewards, holder), groups)
    loss.backward()
    return sum(saved.values())


def memory_scaling(rng: np.random.Generator) -> None:
    print("memory the RRPO part saves for backward (returns, masks, logsumexp):")
    mask_bytes = {}
    for n in (64, 128, 256, 512):
        groups = stack_orders(make_orders(n, rng), n)
        mask_bytes[n] = sum(g.below.numel() for g in groups)
        total = rrpo_part_bytes(n, 1000, rng)
        print(
            f"  {n:4d} trajectories x 1000 steps: {total / 2**20:7.2f} MiB, "
            f"masks {mask_bytes[n] / 2**20:6.2f} MiB ({mask_bytes[n] / n**2:.2f} B per n^2)"
        )
    for steps in (250, 1000, 4000):
        total = rrpo_part_bytes(256, steps, rng)
        print(
            f"   256 trajectories x {steps:4d} steps: {total / 2**20:7.2f} MiB "
            f"({256 * steps / 1e3:.0f}k transitions)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    compare_time(args.repeats, rng)
    memory_scaling(rng)


if __name__ == "__main__":
    main()
