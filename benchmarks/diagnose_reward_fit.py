"""How well a bench job's first reward model tracks the true reward (issue 21, MuJoCo).

Runs a `leopard bench` job's first iteration up to its reward model (the random rollouts, the
first preferences, the demonstrations, TrainRewardModel; `trainer.bench.job.job_loop`, as
`leopard bench` builds it) and prints:

- ``steps``: the reward model's training steps and why it stopped;
- ``step r``: Pearson r of learnt against true per-step rewards over the random rollouts'
  transitions (what the agent is trained on);
- ``return r``: Pearson r of learnt against true returns over the rollouts and the
  demonstrations (what the orderings constrain), with both returns listed;
- ``per-step std``: the spread of learnt and true per-step rewards over those transitions (the
  scale SAC weighs against its entropy bonus).

A model can order whole trajectories right (high ``return r``) from features that say nothing
about which step is better (``step r`` near 0); the agent then gets no usable signal.
``--reward-training KEY=VALUE`` tries another setting (not a default). Example::

    PYTHONPATH=$PWD .venv/bin/python benchmarks/diagnose_reward_fit.py \\
        --method leopard-prefs-pos --seed 0 --demos docs/results/halfcheetah/demos
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Sequence
from typing import Any

import numpy as np

from trainer.bench.job import generated_demonstrations, job_loop, job_setup, seed_job
from trainer.bench.presets import get_preset
from trainer.bench.runner import Job
from trainer.config import parse_assignments
from trainer.envs.ref import EnvRef
from trainer.loop import LeopardLoop
from trainer.reward_training import RewardTrainingResult
from trainer.reward_wrapper import learnt_rewards
from trainer.types import Trajectory


class _FirstRewardModel(Exception):
    """Ends the run once the first reward model is trained."""


def _true_rewards(trajectory: Trajectory) -> np.ndarray:
    if trajectory.rewards is None:
        raise ValueError("a trajectory without true rewards cannot be compared")
    return trajectory.rewards


def _pearson(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    return float(np.corrcoef(np.asarray(a, float), np.asarray(b, float))[0, 1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="leopard/HalfCheetah-v4")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--method", default="leopard-prefs-pos")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--demos", required=True, help="the sweep's demonstration cache")
    parser.add_argument("--reward-training", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()

    preset = get_preset(args.env, args.preset)
    overrides = parse_assignments(args.reward_training, flag="--reward-training")
    job = Job(
        args.env,
        args.method,
        args.seed,
        preset.budget,
        demos_dir=args.demos,
        **preset.job_settings(EnvRef(args.env), overrides),
    )
    seed_job(job)
    setup = job_setup(job)
    loop = job_loop(job, setup, generated_demonstrations(job, setup.amounts), LeopardLoop)
    train = loop.reward_trainer
    results: list[RewardTrainingResult] = []

    def recording_trainer(*args: Any, **kwargs: Any) -> RewardTrainingResult:
        results.append(train(*args, **kwargs))
        return results[-1]

    def stop_after_the_reward_model(event: str, _loop: LeopardLoop) -> None:
        if event == "reward_model":
            raise _FirstRewardModel

    loop.reward_trainer, loop.callback = recording_trainer, stop_after_the_reward_model
    loop.start()
    with contextlib.suppress(_FirstRewardModel):
        loop.iterate()
    loop.parts.close()

    (result,) = results
    rollouts, model = loop.pool, loop.parts.reward_model
    learnt = np.concatenate([learnt_rewards(model, t) for t in rollouts])
    true = np.concatenate([_true_rewards(t) for t in rollouts])
    used = loop.source.demonstrations()  # the first n, as the loop trained on them
    trajectories = [*rollouts, *used.positives, *used.negatives]
    true_returns = [float(_true_rewards(t).sum()) for t in trajectories]
    learnt_returns = [float(learnt_rewards(model, t).sum()) for t in trajectories]
    print(f"{job.method} seed {job.seed} {dict(overrides)}")
    print(f"steps {result.steps} ({result.stop_reason})")
    print(f"step r {_pearson(learnt, true):.3f} over {len(true)} random-rollout transitions")
    print(f"return r {_pearson(learnt_returns, true_returns):.3f}")
    print(f"per-step std: learnt {learnt.std():.3f}, true {true.std():.3f}")
    print("true returns  ", " ".join(f"{x:.0f}" for x in true_returns))
    print("learnt returns", " ".join(f"{x:.1f}" for x in learnt_returns))


if __name__ == "__main__":
    main()
