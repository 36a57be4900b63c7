"""``early_end = "tail_reward"``: an env beyond the paper's that ends before its horizon ends
there for the agent, is recorded exactly as the fixed-horizon env runs it, and pays at the end
what the absorbed steps would have earned, so the agent's discounted return is the
fixed-horizon one (real CartPole-v1, a constructed reward model)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import torch
from gymnasium import spaces

from oracle.synthetic import SyntheticFeedback
from trainer.config import EARLY_ENDS, LoopConfig
from trainer.envs.generic import absorbing_action
from trainer.envs.resolve import resolve_env
from trainer.fragments import sample_fragment_pairs
from trainer.loop import LeopardLoop
from trainer.parts import build_loop_parts, load_loop_parts, seeded_vec_env
from trainer.reward_net import RewardNet
from trainer.reward_wrapper import LearntRewardVecEnv, tail_weight
from trainer.rollout import RecordTrajectories
from trainer.types import Trajectory

PUSH_LEFT = 0  # CartPole's first action: also the absorbing action of a Discrete space
RNG = np.random.default_rng(0)


class _AngleReward(torch.nn.Module):
    """A reward that differs in every state and action: the pole's angle and velocity
    reached, plus 0.5 for pushing right."""

    def forward(self, obs, act, next_obs):
        return 10.0 * next_obs[:, 2] + next_obs[:, 3] + 0.5 * act.double()


def _first_episode(early_end: str, *, learnt: bool, discount: float = 0.9):
    """The first episode of seed 3 pushing left: its recorded trajectory and, per agent step,
    the reward the agent was paid (the learnt one when ``learnt``)."""
    env = resolve_env("CartPole-v1")
    recorder = RecordTrajectories(seeded_vec_env(env, 1, 3, early_end=early_end))  # type: ignore[arg-type]
    venv = (
        LearntRewardVecEnv(recorder, _AngleReward(), discount=discount)  # type: ignore[arg-type]
        if learnt
        else recorder
    )
    venv.reset()
    paid: list[float] = []
    completed: list[Trajectory] = []
    while not completed:
        _, rewards, _, _ = venv.step(np.array([PUSH_LEFT]))
        paid.append(float(rewards[0]))
        completed = recorder.pop_completed()
    venv.close()
    return completed[0], np.array(paid)


def test_the_recorded_trajectory_is_the_fixed_horizon_one() -> None:
    absorbed, absorbed_paid = _first_episode("absorb", learnt=False)
    ended, ended_paid = _first_episode("tail_reward", learnt=False)
    assert len(absorbed_paid) == 500  # the agent stepped through the absorbing state
    assert 5 < len(ended_paid) < 50  # the agent's episode ended when the pole fell
    assert ended.length == absorbed.length == 500
    np.testing.assert_array_equal(ended.observations, absorbed.observations)
    np.testing.assert_array_equal(ended.actions, absorbed.actions)
    np.testing.assert_array_equal(ended.rewards, absorbed.rewards)
    assert ended.render.keys() == absorbed.render.keys()
    for name in absorbed.render:
        np.testing.assert_array_equal(ended.render[name], absorbed.render[name])
    # On the true reward, the absorbing state pays nothing: no tail is added.
    np.testing.assert_array_equal(ended_paid, absorbed_paid[: len(ended_paid)])


def test_the_agents_discounted_return_is_the_fixed_horizon_one() -> None:
    discount = 0.9
    _, absorbed_paid = _first_episode("absorb", learnt=True, discount=discount)
    _, ended_paid = _first_episode("tail_reward", learnt=True, discount=discount)
    steps = len(ended_paid)
    # Up to the terminal step, the same rewards; the terminal step also carries the tail.
    np.testing.assert_allclose(ended_paid[:-1], absorbed_paid[: steps - 1], rtol=1e-6)
    tail = sum(discount**i * absorbed_paid[steps - 1 + i] for i in range(1, 500 - steps + 1))
    np.testing.assert_allclose(ended_paid[-1], absorbed_paid[steps - 1] + tail, rtol=1e-5)
    assert abs(tail) > 1.0  # the tail is worth something here, so the check above bites

    def discounted(rewards: np.ndarray) -> float:
        return float(np.sum(rewards * discount ** np.arange(len(rewards))))

    np.testing.assert_allclose(discounted(ended_paid), discounted(absorbed_paid), rtol=1e-5)


def test_tail_weight_sums_the_discounts_of_the_absorbed_steps() -> None:
    np.testing.assert_allclose(tail_weight(np.array([1, 3]), 0.5), [0.5, 0.5 + 0.25 + 0.125])
    np.testing.assert_array_equal(tail_weight(np.array([4]), 1.0), [4.0])


def test_a_tail_without_the_agents_discount_is_an_error() -> None:
    env = resolve_env("CartPole-v1")
    recorder = RecordTrajectories(seeded_vec_env(env, 1, 3, early_end="tail_reward"))
    venv = LearntRewardVecEnv(recorder, _AngleReward())  # type: ignore[arg-type]
    venv.reset()
    with pytest.raises(RuntimeError, match="discount"):
        for _ in range(500):
            venv.step(np.array([PUSH_LEFT]))
    venv.close()


def test_an_env_that_never_ends_early_is_unchanged() -> None:
    env = resolve_env("Pendulum-v1")
    episodes = []
    for early_end in EARLY_ENDS:
        recorder = RecordTrajectories(seeded_vec_env(env, 1, 5, early_end=early_end))
        recorder.reset()
        for _ in range(200):
            recorder.step(np.array([[0.5]], dtype=np.float32))
        (episode,) = recorder.pop_completed()
        episodes.append(episode)
        recorder.close()
    first, second = episodes
    assert first.length == second.length == 200
    np.testing.assert_array_equal(first.observations, second.observations)
    np.testing.assert_array_equal(first.rewards, second.rewards)


@pytest.mark.parametrize(
    ("space", "expected"),
    [
        (spaces.Discrete(3), 0),
        (spaces.Box(-1.0, 1.0, (2,), np.float32), [0.0, 0.0]),
        (spaces.Box(np.array([0.5, -2.0]), np.array([1.0, -1.0]), dtype=np.float32), [0.5, -1.0]),
        (spaces.MultiDiscrete([3, 2]), [0, 0]),
        (spaces.MultiBinary(3), [0, 0, 0]),
    ],
)
def test_the_absorbing_action_is_a_valid_action(space: spaces.Space, expected: object) -> None:
    action = absorbing_action(space)
    assert space.contains(action)
    np.testing.assert_array_equal(action, expected)


def test_a_box_action_env_pays_its_tail_through_the_real_reward_model() -> None:
    env = resolve_env("LunarLanderContinuous-v3")
    assert env.horizon is not None
    recorder = RecordTrajectories(seeded_vec_env(env, 2, 0, early_end="tail_reward"))
    model = RewardNet(recorder.observation_space, recorder.action_space)
    venv = LearntRewardVecEnv(recorder, model, discount=0.99)
    venv.reset()
    rng = np.random.default_rng(0)
    completed: list[Trajectory] = []
    steps = 0
    while not completed:
        _, rewards, dones, infos = venv.step(rng.uniform(-1, 1, (2, 2)).astype(np.float32))
        assert np.all(np.isfinite(rewards))
        steps += 1
        completed = recorder.pop_completed()
    venv.close()
    assert steps < env.horizon  # random thrust crashes long before the horizon
    (ended,) = [info for info, done in zip(infos, dones, strict=True) if done][:1]
    assert ended["absorbed_steps"] == env.horizon - steps
    trajectory = completed[0]
    assert trajectory.length == env.horizon
    np.testing.assert_array_equal(trajectory.actions[steps:], 0.0)
    assert np.all(trajectory.observations[steps:] == trajectory.observations[steps])


def test_no_fragment_starts_inside_the_absorbed_tail_after_its_first_step() -> None:
    ended, paid = _first_episode("tail_reward", learnt=False)
    assert ended.repeated_tail_start == len(paid)  # the agent's steps, then the padding
    second, _ = _first_episode("absorb", learnt=False)
    pool = [ended, second]
    starts = [ended.repeated_tail_start, second.repeated_tail_start]
    pairs = sample_fragment_pairs([500, 500], 200, fragment_length=32, rng=RNG, last_starts=starts)
    # Every start up to the tail's first step, none after: one wholly absorbed fragment is
    # left (the pole's fall against nothing), where the plain draw gives 469 - len(paid) more.
    assert {f.start for pair in pairs for f in pair} == set(range(len(paid) + 1))
    assert second.repeated_tail_start == len(paid)  # pushing left through it: the same tail
    assert all(pool[f.trajectory_index].length == 500 for pair in pairs for f in pair)


def test_a_trajectory_without_repeated_steps_keeps_every_start() -> None:
    episode, _ = _first_episode("tail_reward", learnt=False)
    pendulum = resolve_env("Pendulum-v1")
    recorder = RecordTrajectories(seeded_vec_env(pendulum, 1, 5, early_end="tail_reward"))
    recorder.reset()
    for step in range(200):
        recorder.step(np.array([[np.sin(step)]], dtype=np.float32))
    (swing,) = recorder.pop_completed()
    recorder.close()
    assert swing.repeated_tail_start == swing.length == 200
    assert episode.repeated_tail_start < episode.length


def _cartpole_loop(
    rollout_steps: int, callback: Callable[[str, LeopardLoop], None] | None = None
) -> LeopardLoop:
    """One iteration of LEOPARD on CartPole-v1 (one env, 64 queries of 32-step fragments)
    answered by the synthetic oracle."""
    config = LoopConfig(
        seed=0,
        iterations=1,
        rollout_steps=rollout_steps,
        n_envs=1,
        queries_per_iteration=64,
        fragment_length=32,
    )
    return LeopardLoop(
        config,
        SyntheticFeedback(rng=np.random.default_rng(0)),
        build_loop_parts(resolve_env("CartPole-v1"), config),
        rng=np.random.default_rng(1),
        callback=callback,
    )


def test_the_loop_asks_about_the_live_part_of_envs_beyond_the_papers() -> None:
    asked: list[tuple[list[Trajectory], list]] = []

    def on_event(event: str, loop: LeopardLoop) -> None:
        if event == "preferences" and loop.query_selection is not None:
            asked.append((list(loop.state.pool), loop.query_selection.pairs))

    loop = _cartpole_loop(1000, on_event)
    loop.run()
    loop.parts.close()
    ((pool, pairs),) = asked
    assert all(t.repeated_tail_start < 100 for t in pool)  # random pushes drop the pole soon
    assert all(f.start <= pool[f.trajectory_index].repeated_tail_start for p in pairs for f in p)


def _pushing_left_model(seed: int = 3) -> tuple[RewardNet, Trajectory]:
    """The reward model `build_loop_parts` makes for CartPole-v1, and its first recorded
    episode pushing left (the absorbing action)."""
    config = LoopConfig(seed=seed, iterations=1, rollout_steps=1000, n_envs=1)
    parts = build_loop_parts(resolve_env("CartPole-v1"), config)
    parts.close()
    episode, _ = _first_episode("tail_reward", learnt=False)
    return parts.reward_model, episode


def test_absorbed_steps_get_the_absorbing_states_own_learnt_reward() -> None:
    model, episode = _pushing_left_model()
    assert model.absorbed_reward is not None
    with torch.no_grad():
        model.absorbed_reward.fill_(0.7)
        obs = torch.as_tensor(episode.observations)
        act = torch.as_tensor(episode.actions)
        absorbed = model.absorbed(obs[:-1], act, obs[1:]).numpy()
        rewards = model(obs[:-1], act, obs[1:]).numpy()
    tail = episode.repeated_tail_start
    np.testing.assert_array_equal(absorbed, np.arange(500) >= tail)
    np.testing.assert_allclose(rewards[tail:], 0.7)
    # The live steps, pushing left as the padding does, are the MLP's, not the absorbed value.
    assert np.all(np.abs(rewards[:tail] - 0.7) > 1e-3)
    assert len(set(rewards[:tail].round(6))) == tail


def test_the_tail_pays_the_absorbing_states_learnt_reward() -> None:
    model, episode = _pushing_left_model()
    assert model.absorbed_reward is not None
    with torch.no_grad():
        model.absorbed_reward.fill_(0.7)
    recorder = RecordTrajectories(
        seeded_vec_env(resolve_env("CartPole-v1"), 1, 3, early_end="tail_reward")
    )
    venv = LearntRewardVecEnv(recorder, model, discount=0.9)
    venv.reset()
    paid = []
    while not recorder.pop_completed():
        paid.append(float(venv.step(np.array([PUSH_LEFT]))[1][0]))
    venv.close()
    steps = episode.repeated_tail_start
    assert len(paid) == steps
    last = episode.observations[steps - 1 : steps + 1]
    with torch.no_grad():
        terminal = float(
            model(torch.as_tensor(last[:1]), torch.tensor([PUSH_LEFT]), torch.as_tensor(last[1:]))
        )
    expected = terminal + 0.7 * float(tail_weight(np.array([500 - steps]), 0.9)[0])
    np.testing.assert_allclose(paid[-1], expected, rtol=1e-5)


def test_the_normaliser_sees_the_live_observations_only() -> None:
    model, episode = _pushing_left_model()
    live = episode.observations[: episode.repeated_tail_start + 1]
    np.testing.assert_array_equal(model.normalizer_observations(episode), live)
    plain = RewardNet(model.observation_space, model.action_space)
    np.testing.assert_array_equal(plain.normalizer_observations(episode), episode.observations)


def test_a_model_without_absorbing_state_is_the_plain_one() -> None:
    """The paper's envs build their reward model without an absorbing action: the same
    parameters, initial weights and saved keys as before it existed."""
    env = resolve_env("CartPole-v1")
    probe = env.make()
    torch.manual_seed(0)
    plain = RewardNet(probe.observation_space, probe.action_space)
    torch.manual_seed(0)
    absorbing = RewardNet(
        probe.observation_space,
        probe.action_space,
        absorbing_action=absorbing_action(probe.action_space),
    )
    probe.close()
    assert plain.absorbed_reward is None and plain.absorbing_action is None
    assert set(absorbing.state_dict()) == set(plain.state_dict()) | {"absorbed_reward"}
    for name, weights in plain.state_dict().items():
        torch.testing.assert_close(absorbing.state_dict()[name], weights, rtol=0, atol=0)


def test_padding_with_a_real_action_does_not_teach_that_actions_worth() -> None:
    """Random CartPole-v1 episodes fall after about 22 of 500 steps and are padded with "push
    left". Learnt from the oracle, both actions of live steps are worth about the same, and
    clearly more than the absorbing state. When the MLP learnt the padding too (config seeds
    0-3), the margin was 0.06-0.15 and pushing left was worth 0.12-0.20 less than pushing
    right; with the absorbing state's own value, margins 0.41-0.62, gaps 0.03-0.14."""
    loop = _cartpole_loop(2000)
    loop.start()
    pool = loop.state.new_trajectories
    loop.iterate()
    loop.parts.close()
    model = loop.parts.reward_model
    assert model.absorbed_reward is not None
    live = [t.repeated_tail_start for t in pool]
    obs = torch.as_tensor(
        np.concatenate([t.observations[:n] for t, n in zip(pool, live, strict=True)])
    )
    reached = torch.as_tensor(
        np.concatenate([t.observations[1 : n + 1] for t, n in zip(pool, live, strict=True)])
    )
    actions = np.concatenate([t.actions[:n] for t, n in zip(pool, live, strict=True)])
    with torch.no_grad():
        rewards = model(obs, torch.as_tensor(actions), reached).numpy()
    left, right = rewards[actions == PUSH_LEFT].mean(), rewards[actions != PUSH_LEFT].mean()
    margin = min(left, right) - float(model.absorbed_reward.detach().mean())
    assert margin > 0.2
    assert abs(left - right) < 0.5 * margin


def test_an_env_that_never_ends_early_gets_the_same_learnt_rewards() -> None:
    env = resolve_env("Pendulum-v1")
    recorder = RecordTrajectories(seeded_vec_env(env, 1, 5, early_end="tail_reward"))
    recorder.reset()
    for step in range(200):
        recorder.step(np.array([[0.0 if step % 2 else np.sin(step)]], dtype=np.float32))
    (swing,) = recorder.pop_completed()
    recorder.close()
    space = recorder.observation_space, recorder.action_space
    torch.manual_seed(0)
    plain = RewardNet(*space)
    torch.manual_seed(0)
    model = RewardNet(*space, absorbing_action=absorbing_action(recorder.action_space))
    np.testing.assert_array_equal(model.normalizer_observations(swing), swing.observations)
    obs, act = torch.as_tensor(swing.observations), torch.as_tensor(swing.actions)
    assert not model.absorbed(obs[:-1], act, obs[1:]).any()  # half its actions are 0.0
    with torch.no_grad():
        torch.testing.assert_close(
            model(obs[:-1], act, obs[1:]), plain(obs[:-1], act, obs[1:]), rtol=0, atol=0
        )


def test_the_absorbing_states_value_is_saved_and_loaded(tmp_path: Path) -> None:
    env = resolve_env("CartPole-v1")
    config = LoopConfig(seed=0, iterations=1, rollout_steps=1000, n_envs=1)
    parts = build_loop_parts(env, config)
    assert parts.reward_model.absorbed_reward is not None
    with torch.no_grad():
        parts.reward_model.absorbed_reward.fill_(-0.3)
    parts.save(tmp_path)
    parts.close()
    loaded = load_loop_parts(env, config, tmp_path)
    loaded.close()
    model = loaded.reward_model
    assert model.absorbed_reward is not None and model.absorbing_action is not None
    np.testing.assert_array_equal(
        model.absorbed_reward.detach().numpy(), np.array([-0.3], dtype=np.float32)
    )
    np.testing.assert_array_equal(model.absorbing_action.numpy(), [[PUSH_LEFT]])
