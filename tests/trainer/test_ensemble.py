"""The reward-model ensemble: batched members, bootstraps, and the mean as the agent's reward."""

from __future__ import annotations

from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch

import trainer.envs  # noqa: F401  (registers the leopard envs)
from trainer.baselines.ailp import AilpLoss
from trainer.config import RewardNetConfig, RewardTrainingConfig
from trainer.dataset import Bootstrap, FeedbackBatch, FeedbackDataset
from trainer.envs.ref import EnvRef
from trainer.leopard_loss import LeopardLoss, LossFactory
from trainer.parts import seeded_vec_env
from trainer.reward_net import EnsembleLinear, RewardNet, member_fragment_returns
from trainer.reward_training import train_reward_model
from trainer.reward_wrapper import LearntRewardVecEnv
from trainer.rrpo import preference_orders, rrpo_fragment_terms, rrpo_member_terms, stack_orders
from trainer.types import Fragment, Preference, Trajectory

OBS = gym.spaces.Box(-np.inf, np.inf, (3,))
ACT = gym.spaces.Box(-1.0, 1.0, (2,))
CLIFF = "leopard/CliffWalking-v0"


def _trajectory(rng: np.random.Generator, steps: int = 20) -> Trajectory:
    observations = rng.normal(size=(steps + 1, 3)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(steps, 2)).astype(np.float32)
    return Trajectory(observations, actions, np.zeros(steps))


def _preference_dataset(rng: np.random.Generator, n_prefs: int) -> FeedbackDataset:
    agent = [_trajectory(rng) for _ in range(6)]
    preferences = [
        Preference(Fragment(int(rng.integers(6)), 0, 8), Fragment(int(rng.integers(6)), 8, 8), "a")
        for _ in range(n_prefs)
    ]
    return FeedbackDataset(agent=tuple(agent), preferences=tuple(preferences))


def _member(ensemble: RewardNet, k: int) -> RewardNet:
    """A single model holding member ``k``'s weights."""
    config = ensemble.config.model_copy(update={"ensemble_size": 1})
    single = RewardNet(ensemble.observation_space, ensemble.action_space, config)
    with torch.no_grad():
        for mine, theirs in zip(single.mlp, ensemble.mlp, strict=True):
            if isinstance(theirs, EnsembleLinear):
                assert isinstance(mine, torch.nn.Linear)
                mine.weight.copy_(theirs.weight[k])
                mine.bias.copy_(theirs.bias[k])
    return single


def test_members_are_one_batched_layer_each_and_each_is_its_own_mlp() -> None:
    ensemble = RewardNet(OBS, ACT, RewardNetConfig(ensemble_size=4, hidden_sizes=(16, 8)))
    linear = [layer for layer in ensemble.mlp if isinstance(layer, EnsembleLinear)]
    assert [tuple(layer.weight.shape) for layer in linear] == [(4, 16, 8), (4, 8, 16), (4, 1, 8)]
    trajectories = [_trajectory(np.random.default_rng(i)) for i in range(3)]
    with torch.no_grad():
        members = member_fragment_returns(ensemble, trajectories)
        for k in range(4):
            alone = member_fragment_returns(_member(ensemble, k), trajectories)[0]
            torch.testing.assert_close(members[k], alone)
    assert not torch.allclose(members[0], members[1])  # initialised apart


def test_a_single_member_draws_the_single_models_initial_weights() -> None:
    torch.manual_seed(3)
    single = RewardNet(OBS, ACT)
    torch.manual_seed(3)
    ensemble = RewardNet(OBS, ACT, RewardNetConfig(ensemble_size=3))
    for layer, stacked in zip(single.mlp, ensemble.mlp, strict=True):
        if isinstance(layer, torch.nn.Linear):
            assert isinstance(stacked, EnsembleLinear)
            torch.testing.assert_close(stacked.weight[0], layer.weight, rtol=0, atol=0)


def test_the_agent_is_rewarded_with_the_members_mean() -> None:
    """Members reward reaching cell c with c, 2c and 6c; the wrapper must pay 3c."""
    config = RewardNetConfig(
        ensemble_size=3, hidden_sizes=(), inputs=("next_obs",), normalize_observations=False
    )
    inner = seeded_vec_env(EnvRef(CLIFF), 3, 0)
    model = RewardNet(inner.observation_space, inner.action_space, config)
    (layer,) = model.mlp
    assert isinstance(layer, EnsembleLinear)
    with torch.no_grad():
        cells = torch.arange(48, dtype=torch.float32)
        layer.weight.copy_(torch.stack([s * cells for s in (1.0, 2.0, 6.0)])[:, None, :])
        layer.bias.zero_()
    venv = LearntRewardVecEnv(inner, model)
    venv.reset()
    _, rewards, _, _ = venv.step(np.array([0, 1, 3]))
    # up from 36 -> 24; right from 36 -> the cliff, back to 36; left into the wall -> 36
    np.testing.assert_array_equal(rewards, [3 * 24.0, 3 * 36.0, 3 * 36.0])


def test_bootstraps_resample_each_source_to_its_size_and_differ_between_members() -> None:
    dataset = _preference_dataset(np.random.default_rng(0), n_prefs=40)
    bootstrap = Bootstrap.draw(dataset, 5, np.random.default_rng(1))
    counts = bootstrap.counts["preferences"]
    assert counts.shape == (5, 40) and (counts.sum(axis=1) == 40).all()
    assert bootstrap.counts["agent"].shape == (5, 6)
    assert len({tuple(row) for row in counts}) == 5
    assert (counts == 0).any(axis=1).all()  # every member leaves some preferences out


def test_a_members_loss_is_the_single_models_loss_on_its_resample() -> None:
    rng = np.random.default_rng(2)
    dataset = _preference_dataset(rng, n_prefs=3)
    ensemble = RewardNet(OBS, ACT, RewardNetConfig(ensemble_size=2))
    config = RewardTrainingConfig()
    everything = np.arange(3, dtype=np.int64)
    empty = np.zeros(0, dtype=np.int64)
    multiplicity = {"positive": np.zeros((2, 0)), "negative": np.zeros((2, 0))}
    multiplicity |= {"agent": np.ones((2, 6))}
    multiplicity |= {"preferences": np.array([[2.0, 1.0, 0.0], [0.0, 0.0, 3.0]])}
    batch = FeedbackBatch(empty, empty, np.arange(6), everything, member_weights=multiplicity)
    per_member = LeopardLoss(dataset, config)
    both = per_member(ensemble, batch)
    alone = []
    for k, picks in enumerate(([0, 0, 1], [2, 2, 2])):
        resample = FeedbackDataset(
            agent=dataset.agent, preferences=tuple(dataset.preferences[i] for i in picks)
        )
        plain = FeedbackBatch(empty, empty, np.arange(6), everything)
        alone.append(LeopardLoss(resample, config)(_member(ensemble, k), plain))
    torch.testing.assert_close(both, torch.stack(alone).mean())


def test_an_ailp_members_loss_is_the_single_models_loss_on_its_resample() -> None:
    rng = np.random.default_rng(3)
    dataset = _preference_dataset(rng, n_prefs=3)
    dataset = replace(dataset, positives=tuple(_trajectory(rng) for _ in range(3)))
    ensemble = RewardNet(OBS, ACT, RewardNetConfig(ensemble_size=2))
    three, empty = np.arange(3, dtype=np.int64), np.zeros(0, dtype=np.int64)
    multiplicity = {
        "positive": np.array([[2.0, 1.0, 0.0], [0.0, 0.0, 3.0]]),
        "negative": np.zeros((2, 0)),
        "agent": np.array([[1.0] * 6, [0.0, 2.0, 0.0, 2.0, 1.0, 1.0]]),
        "preferences": np.array([[2.0, 1.0, 0.0], [0.0, 1.0, 2.0]]),
    }
    weighted = FeedbackBatch(three, empty, np.arange(6), three, member_weights=multiplicity)
    loss = AilpLoss(dataset, RewardTrainingConfig())
    alone = []
    for k in range(2):
        # Member k's resample: each item repeated as often as its multiplicity.
        picks = {
            name: np.repeat(np.arange(len(m[k])), m[k].astype(int))
            for name, m in multiplicity.items()
        }
        plain = FeedbackBatch(picks["positive"], empty, picks["agent"], picks["preferences"])
        alone.append(loss(_member(ensemble, k), plain))
    torch.testing.assert_close(loss(ensemble, weighted), torch.stack(alone).mean())


@pytest.mark.parametrize("loss_factory", [LeopardLoss, AilpLoss])
def test_members_started_alike_end_apart_on_their_bootstraps(loss_factory: LossFactory) -> None:
    dataset = _preference_dataset(np.random.default_rng(4), n_prefs=60)
    ensemble = RewardNet(OBS, ACT, RewardNetConfig(ensemble_size=2))
    with torch.no_grad():
        for layer in ensemble.mlp:
            if isinstance(layer, EnsembleLinear):
                layer.weight[1] = layer.weight[0]
                layer.bias[1] = layer.bias[0]
    config = RewardTrainingConfig(convergence_window=8)
    rng = np.random.default_rng(5)
    result = train_reward_model(
        ensemble, dataset, rng=rng, config=config, loss_factory=loss_factory
    )
    assert result.steps > 0
    with torch.no_grad():
        returns = member_fragment_returns(ensemble, list(dataset.agent))
    assert float((returns[0] - returns[1]).abs().max()) > 1e-3


def test_member_terms_are_each_members_rrpo_terms() -> None:
    returns = torch.tensor([[0.0, 1.0, 3.0, -2.0], [2.0, -1.0, 0.5, 0.5]])
    orders = stack_orders(preference_orders([(0, 1), (3, 2), (1, 2)]), 4)
    terms, counts = rrpo_member_terms(returns, orders)
    for k in range(2):
        alone, alone_counts = rrpo_fragment_terms(returns[k], orders)
        torch.testing.assert_close(terms[k], alone)
        assert counts.tolist() == alone_counts.tolist()


def test_baseline_losses_refuse_an_ensemble() -> None:
    from trainer.baselines.bradley_terry import BradleyTerryLoss

    dataset = _preference_dataset(np.random.default_rng(6), n_prefs=4)
    ensemble = RewardNet(OBS, ACT, RewardNetConfig(ensemble_size=2))
    with pytest.raises(ValueError, match="needs a loss that trains each member"):
        train_reward_model(
            ensemble, dataset, rng=np.random.default_rng(0), loss_factory=BradleyTerryLoss
        )


def test_distinct_transitions_give_the_dense_rewards_and_gradients() -> None:
    venv = seeded_vec_env(EnvRef(CLIFF), 1, 0)
    model = RewardNet(venv.observation_space, venv.action_space, RewardNetConfig(ensemble_size=3))
    assert model.distinct_transitions
    rng = np.random.default_rng(0)
    obs, act = torch.as_tensor(rng.integers(0, 48, 500)), torch.as_tensor(rng.integers(0, 4, 500))
    next_obs = torch.as_tensor(rng.integers(0, 48, 500))
    distinct = model.member_rewards(obs, act, next_obs)
    (distinct**2).sum().backward()
    grads = [p.grad.clone() for p in model.parameters() if p.grad is not None]
    model.zero_grad()
    model.distinct_transitions = False
    dense = model.member_rewards(obs, act, next_obs)
    (dense**2).sum().backward()
    torch.testing.assert_close(distinct, dense)
    for got, want in zip(grads, [p.grad for p in model.parameters()], strict=True):
        torch.testing.assert_close(got, want)


def _centred_spread(model: RewardNet, obs: torch.Tensor, act: torch.Tensor) -> float:
    """The members' mean spread over these transitions, each member centred on its mean."""
    with torch.no_grad():
        members = model.member_rewards(obs, act, obs)
    centred = members - members.mean(dim=1, keepdim=True)
    return float(centred.std(dim=0).mean())


def _trained_ensemble(dataset: FeedbackDataset, prior_scale: float) -> RewardNet:
    torch.manual_seed(0)
    ensemble = RewardNet(OBS, ACT, RewardNetConfig(ensemble_size=4, prior_scale=prior_scale))
    ensemble.update_normalizer(np.concatenate([t.observations for t in dataset.agent]))
    train_reward_model(ensemble, dataset, rng=np.random.default_rng(7))
    return ensemble


def test_random_priors_are_saved_never_trained_and_keep_the_members_apart() -> None:
    dataset = _preference_dataset(np.random.default_rng(6), n_prefs=60)
    torch.manual_seed(0)
    untrained = RewardNet(OBS, ACT, RewardNetConfig(ensemble_size=4, prior_scale=10.0))
    ensemble = _trained_ensemble(dataset, prior_scale=10.0)
    assert ensemble.prior is not None and untrained.prior is not None
    for drawn, kept in zip(untrained.prior.parameters(), ensemble.prior.parameters(), strict=True):
        torch.testing.assert_close(drawn, kept, rtol=0, atol=0)
    for drawn, trained in zip(untrained.mlp.parameters(), ensemble.mlp.parameters(), strict=True):
        assert not torch.equal(drawn, trained)
    # Off the data (observations 6 standard deviations out) the priors keep the members apart.
    rng = np.random.default_rng(8)
    obs = torch.as_tensor(np.concatenate([t.observations[:-1] for t in dataset.agent]))
    act = torch.as_tensor(np.concatenate([t.actions for t in dataset.agent]))
    off = obs + torch.as_tensor(rng.choice([-6.0, 6.0], size=obs.shape), dtype=obs.dtype)
    without = _trained_ensemble(dataset, prior_scale=0.0)
    assert _centred_spread(ensemble, off, act) > 3 * _centred_spread(without, off, act)
    # A model restored from the saved weights has the same priors.
    torch.manual_seed(1)
    restored = RewardNet(OBS, ACT, ensemble.config)
    restored.load_state_dict(ensemble.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(
            restored.member_rewards(off, act, off), ensemble.member_rewards(off, act, off)
        )


def test_priors_need_an_ensemble() -> None:
    with pytest.raises(ValueError, match="prior_scale needs ensemble_size >= 2"):
        RewardNetConfig(prior_scale=1.0)
