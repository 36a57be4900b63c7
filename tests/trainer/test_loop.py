"""A short LEOPARD run (Algorithm 1) on the paper's fixed-horizon CliffWalking."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from oracle.ground_truth import preference_rewards_for
from oracle.synthetic import SyntheticFeedback
from tests.support.cliff_walks import CLIFF, DOWN, RIGHT, UP, scripted_walk
from trainer.config import LoopConfig, RewardTrainingConfig
from trainer.envs.ref import EnvRef
from trainer.loop import LeopardLoop
from trainer.parts import build_loop_parts, seeded_vec_env
from trainer.rollout import collect_trajectories
from trainer.types import DemonstrationSet


def _demonstrations() -> DemonstrationSet:
    # Along the cliff edge to the goal, then stay there by pushing against the bottom wall.
    good = scripted_walk([UP] + [RIGHT] * 11 + [DOWN] * 238)
    slower = scripted_walk([UP, UP] + [RIGHT] * 11 + [DOWN] * 237)
    assert good.true_return > slower.true_return > 1000
    return DemonstrationSet(positives=(good, slower))


def test_short_leopard_run_beats_the_random_policy_clearly() -> None:
    """LEOPARD from synthetic preferences and two scripted demonstrations on CliffWalking.

    The random policy walks into the cliff about nine times per 250-step episode (mean return
    about -2500, per-episode spread about 600). Merely learning to keep off the cliff is worth
    about +2250 (a -1 per step agent scores -250), so we require the trained agent's mean
    ground-truth return over 8 episodes to beat the random policy's mean (20 episodes) by at
    least 1000: more than 7 standard errors of the random mean, and out of reach of any agent
    that still falls off regularly, yet well short of the improvement this 40k-step budget
    reaches (about 2250), so the test is not flaky.
    """
    torch.set_num_threads(1)
    random_returns = [
        t.true_return
        for t in collect_trajectories(
            seeded_vec_env(EnvRef(CLIFF), 4, 100), None, 20 * 250, rng=np.random.default_rng(100)
        )
    ]
    config = LoopConfig(
        rollout_steps=40_000,
        queries_per_iteration=50,
        fragment_length=16,
        iterations=4,
        reward_training=RewardTrainingConfig(split_demonstrations=True),
    )
    source = SyntheticFeedback(
        rng=np.random.default_rng(1),
        demonstrations=_demonstrations(),
        step_rewards=preference_rewards_for(EnvRef(CLIFF)),
    )
    phases: list[str] = []
    rolled: list[tuple[int, int]] = []
    loop = LeopardLoop(
        config,
        source,
        build_loop_parts(EnvRef(CLIFF), config),
        rng=np.random.default_rng(2),
        callback=lambda event, _: phases.append(event),
        rollout_progress=lambda *steps: rolled.append(steps),
    )
    reports = loop.run()

    assert phases == ["random_rollouts"] + ["preferences", "reward_model", "agent"] * 4
    assert rolled[-1] == (config.steps_per_iteration, config.steps_per_iteration)
    assert [r.iteration for r in reports] == [1, 2, 3, 4]
    assert all(r.reward_training.steps > 0 for r in reports)
    last = reports[-1]
    assert last.feedback_counts["positive"] == 2
    assert last.feedback_counts["preferences"] + last.feedback_counts["equal"] == 200
    assert last.feedback_counts["agent_trajectories"] == 4 * 32  # 8000 steps of 250 per phase
    assert len(last.agent_returns) > 0
    evaluation = collect_trajectories(loop.parts.venv, loop.parts.agent, 8 * 250)
    trained = float(np.mean([t.true_return for t in evaluation]))
    baseline = float(np.mean(random_returns))
    assert trained > baseline + 1000, f"trained {trained:.0f} vs random {baseline:.0f}"


def test_iterating_before_the_random_rollouts_is_refused() -> None:
    config = LoopConfig(rollout_steps=1000, queries_per_iteration=8, iterations=1)
    source = SyntheticFeedback(rng=np.random.default_rng(0))
    loop = LeopardLoop(
        config, source, build_loop_parts(EnvRef(CLIFF), config), rng=np.random.default_rng(0)
    )
    with pytest.raises(RuntimeError, match="call start"):
        loop.iterate()


def test_loop_config_rejects_budgets_that_cannot_be_split() -> None:
    with pytest.raises(ValueError, match=r"must cover iterations \+ 1 = 9 phases"):
        LoopConfig(rollout_steps=5)
    config = LoopConfig(rollout_steps=90_001, queries_per_iteration=2)
    assert config.steps_per_iteration == 10_000
