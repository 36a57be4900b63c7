"""Recording trajectories, the learnt-reward wrapper and fragment sampling on real envs."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import trainer.envs  # noqa: F401  (registers the leopard envs)
from trainer.envs.ref import EnvRef
from trainer.fragments import sample_fragment_pairs
from trainer.parts import seeded_vec_env
from trainer.reward_net import RewardNet
from trainer.reward_wrapper import LearntRewardVecEnv
from trainer.rollout import RecordTrajectories, collect_trajectories

CLIFF = "leopard/CliffWalking-v0"


def test_random_rollouts_record_full_episodes_with_true_rewards() -> None:
    from trainer.envs.cliff_walking import trajectory_rewards

    venv = seeded_vec_env(EnvRef(CLIFF), 2, 0)
    episodes = collect_trajectories(venv, None, 2 * 250 + 2, rng=np.random.default_rng(0))
    assert len(episodes) == 2
    for episode in episodes:
        assert episode.length == 250
        true, _ = trajectory_rewards(episode.observations, episode.actions)
        np.testing.assert_array_equal(episode.rewards, true)  # consistent dynamics + reward


def test_random_rollouts_report_their_steps_about_every_percent() -> None:
    venv = seeded_vec_env(EnvRef(CLIFF), 2, 0)
    seen: list[tuple[int, int]] = []
    collect_trajectories(
        venv, None, 2001, rng=np.random.default_rng(0), progress=lambda *p: seen.append(p)
    )
    # 2001 steps over 2 envs round up to 1001 vector steps: 2002 env steps in all.
    assert {steps for _, steps in seen} == {2002}
    done = [d for d, _ in seen]
    assert done == sorted(set(done)) and done[-1] == 2002
    assert 100 <= len(seen) <= 101


def test_lunar_lander_records_its_seed_constant() -> None:
    venv = seeded_vec_env(EnvRef("leopard/LunarLander-v0"), 1, 5)
    (episode,) = collect_trajectories(venv, None, 250, rng=np.random.default_rng(0))
    assert episode.render["seed"].shape == ()
    assert episode.observations.shape == (251, 8)


class _CellReward(torch.nn.Module):
    """A reward of 10 x the cell reached, to check which s' the wrapper passes."""

    def forward(self, obs, act, next_obs):
        return 10.0 * next_obs.double()


def test_wrapper_uses_the_model_once_per_step_and_keeps_true_reward() -> None:
    inner = RecordTrajectories(seeded_vec_env(EnvRef(CLIFF), 3, 0))
    model = RewardNet(inner.observation_space, inner.action_space)
    calls = []
    model.register_forward_hook(lambda module, args, out: calls.append(args[0].shape[0]))
    venv = LearntRewardVecEnv(inner, model)
    venv.reset()
    for _ in range(10):
        _, rewards, _, infos = venv.step(np.array([0, 1, 2]))
        assert rewards.shape == (3,) and all("true_reward" in info for info in infos)
    assert calls == [3] * 10  # one batched forward per vector step

    venv.set_reward_model(_CellReward())  # type: ignore[arg-type]
    venv.reset()
    _, rewards, _, infos = venv.step(np.array([0, 1, 3]))
    # up from 36 -> 24; right from 36 -> the cliff, back to 36; left into the wall -> 36
    np.testing.assert_array_equal(rewards, [240.0, 360.0, 360.0])
    assert [info["true_reward"] for info in infos] == [-1.0, -100.0, -1.0]


def test_wrapper_scores_the_terminal_observation_at_episode_end() -> None:
    venv = LearntRewardVecEnv(seeded_vec_env(EnvRef(CLIFF), 1, 0), _CellReward())  # type: ignore[arg-type]
    venv.reset()
    for _ in range(249):
        venv.step(np.array([0]))  # up, then against the top wall: cell 0 .. 0
    observations, rewards, dones, infos = venv.step(np.array([1]))  # right: cell 1
    assert dones[0] and infos[0]["terminal_observation"] == 1
    assert np.asarray(observations)[0] == 36  # already the next episode's start
    assert rewards[0] == 10.0


def test_recorder_inside_the_wrapper_records_true_rewards_while_learning() -> None:
    inner = RecordTrajectories(seeded_vec_env(EnvRef(CLIFF), 2, 0))
    venv = LearntRewardVecEnv(inner, RewardNet(inner.observation_space, inner.action_space))
    venv.reset()
    for _ in range(260):
        venv.step(np.array([1, 0]))
    first, second = inner.pop_completed()
    assert first.true_return == 250 * -100.0  # walks into the cliff every step
    assert second.true_return == 250 * -1.0
    assert inner.pop_completed() == []


def test_fragment_pairs_are_valid_and_biased_to_the_newest() -> None:
    rng = np.random.default_rng(0)
    lengths = [250] * 8 + [10] + [250] * 2
    pairs = sample_fragment_pairs(
        lengths, 500, fragment_length=16, rng=rng, n_newest=2, newest_fraction=0.8
    )
    fragments = [f for pair in pairs for f in pair]
    assert all(f.length == 16 and f.stop <= lengths[f.trajectory_index] for f in fragments)
    assert all(a != b for a, b in pairs)
    assert all(f.trajectory_index != 8 for f in fragments)  # too short for a fragment
    newest_share = np.mean([f.trajectory_index >= 9 for f in fragments])
    # 0.8 from the two newest plus 0.2 x 2/10 of the rest by chance: 0.84 expected.
    assert 0.79 < newest_share < 0.89
    unbiased = sample_fragment_pairs(
        lengths, 500, fragment_length=16, rng=rng, n_newest=2, newest_fraction=0.0
    )
    assert np.mean([f.trajectory_index >= 9 for p in unbiased for f in p]) < 0.3


def test_fragment_sampling_rejects_impossible_requests() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="no two distinct fragments of length 16"):
        sample_fragment_pairs([10, 16], 1, fragment_length=16, rng=rng)
    with pytest.raises(ValueError, match="newest_fraction"):
        sample_fragment_pairs([20], 1, fragment_length=4, rng=rng, newest_fraction=2.0)


def test_last_starts_cap_each_trajectorys_starts() -> None:
    lengths = [100, 100, 40]
    capped = sample_fragment_pairs(
        lengths, 300, fragment_length=16, rng=np.random.default_rng(3), last_starts=[5, 200, 0]
    )
    starts: dict[int, set[int]] = {0: set(), 1: set(), 2: set()}
    for fragment in (f for pair in capped for f in pair):
        starts[fragment.trajectory_index].add(fragment.start)
    assert starts[0] == set(range(6))
    assert max(starts[1]) <= 84 and len(starts[1]) > 50  # a cap past the end changes nothing
    assert starts[2] == {0}
    # Caps that allow every start draw exactly what no caps draw.
    free = [n - 16 for n in lengths]
    same = [
        sample_fragment_pairs(
            lengths, 50, fragment_length=16, rng=np.random.default_rng(4), last_starts=caps
        )
        for caps in (None, free)
    ]
    assert same[0] == same[1]
    with pytest.raises(ValueError, match="no two distinct fragments"):
        sample_fragment_pairs(
            [50], 1, fragment_length=16, rng=np.random.default_rng(0), last_starts=[0]
        )
