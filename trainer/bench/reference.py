"""RL on the true reward: the reference row of a benchmark sweep (method ``true-reward``).

The same agent, rollouts and budget as every other method (Algorithm 1's random-rollout phase,
then ``iterations`` phases of agent training, scored the same way), but the agent learns from
the env's own reward and there is no feedback or reward model at all. It shows what the budget
buys when the reward is known. A method can beat it: CliffWalking's true reward is sparse, and
a learnt reward can be easier to optimise.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from trainer.agent import agent_settings, make_agent
from trainer.bench.runner import Job
from trainer.parts import seeded_vec_env
from trainer.rollout import RecordTrajectories, collect_trajectories
from trainer.types import Trajectory


def _mean_return(episodes: list[Trajectory]) -> float:
    return float(np.mean([t.true_return for t in episodes])) if episodes else float("nan")


def run_true_reward_job(job: Job) -> dict[str, Any]:
    """Train the env's agent on its true reward under the job's budget.

    Returns ``returns`` as `trainer.bench.job.run_job_with` does (index 0: the random
    rollouts, drawn with the same generator as `LeopardLoop`, so they match every other
    method's for the seed), an empty ``reward_model`` list and zero ``feedback``.
    """
    env, budget = job.env, job.budget
    probe = env.make()
    n_envs = agent_settings(env.id, probe.action_space).n_envs
    probe.close()
    # The true reward of the absorbing state is 0: ending there costs the agent nothing.
    venv = seeded_vec_env(env, n_envs, job.seed, early_end="tail_reward")
    recorder = RecordTrajectories(venv)
    steps = budget.steps_per_iteration
    agent = make_agent(
        env.id, recorder, seed=job.seed, planned_timesteps=budget.agent_timesteps, device=job.device
    )
    rng = np.random.default_rng([job.seed, 0])
    returns = [_mean_return(collect_trajectories(recorder, None, steps, rng=rng))]
    recorder.pop_completed()  # the random episodes, already scored above
    for _ in range(budget.iterations):
        agent.learn(total_timesteps=steps, reset_num_timesteps=False)
        returns.append(_mean_return(recorder.pop_completed()))
    recorder.close()
    return {
        "returns": returns,
        "reward_model": [],
        "feedback": {"n_prefs": 0, "n_pos_demos": 0, "n_neg_demos": 0},
        "reward_training": None,
    }
