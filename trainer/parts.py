"""The parts Algorithm 1 drives, built outside the loop: environments, reward model, agent.

`trainer.loop.LeopardLoop` is handed these (as `imitation` injects its trajectory generator and
reward trainer), so a caller builds them fresh (`build_loop_parts`) or straight from a
checkpoint (`load_loop_parts`), without a throw-away agent, on the configured device.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.utils import get_device
from stable_baselines3.common.vec_env import DummyVecEnv

from trainer.agent import agent_class, agent_discount, agent_settings, make_agent
from trainer.config import EarlyEnd, LoopConfig
from trainer.envs.generic import absorbing_action
from trainer.envs.ref import EnvRef
from trainer.reward_net import RewardNet
from trainer.reward_wrapper import LearntRewardVecEnv
from trainer.rollout import RecordTrajectories

logger = logging.getLogger(__name__)

AGENT_FILE = "agent.zip"
REPLAY_BUFFER_FILE = "replay_buffer.pkl"
REWARD_MODEL_FILE = "reward_model.pt"


def seeded_vec_env(
    env: EnvRef, n_envs: int, seed: int, *, early_end: EarlyEnd = "absorb"
) -> DummyVecEnv:
    """``n_envs`` copies of ``env`` in one process, seeded ``seed, seed + 1, ...``; an env
    beyond the paper's ends its episodes early for the agent under ``early_end``
    "tail_reward" (`LoopConfig`), and the paper's envs are made as they are."""
    make = env.make
    if env.is_generic and early_end == "tail_reward":
        make = partial(env.make, terminate_early=True)
    venv = DummyVecEnv([make for _ in range(n_envs)])
    venv.seed(seed)
    return venv


@dataclass
class LoopParts:
    """What one run rolls out and trains.

    Attributes:
        env: the env it runs.
        recorder: the vectorised env, recording every episode that passes through it.
        venv: ``recorder`` with the learnt reward in place of the env's.
        reward_model: the learnt reward, trained in place.
        agent: the SB3 agent, learning on ``venv``.
    """

    env: EnvRef
    recorder: RecordTrajectories
    venv: LearntRewardVecEnv
    reward_model: RewardNet
    agent: BaseAlgorithm

    def save(self, directory: Path) -> None:
        """Write the reward model's weights and the agent (with SAC's replay buffer)."""
        torch.save(self.reward_model.state_dict(), directory / REWARD_MODEL_FILE)
        self.agent.save(directory / AGENT_FILE)
        if isinstance(self.agent, OffPolicyAlgorithm):
            self.agent.save_replay_buffer(directory / REPLAY_BUFFER_FILE)

    def close(self) -> None:
        self.venv.close()


def _environments(env: EnvRef, config: LoopConfig) -> tuple[RecordTrajectories, RewardNet]:
    probe = env.make()
    n_envs = config.n_envs or agent_settings(env.id, probe.action_space).n_envs
    venv = seeded_vec_env(env, n_envs, config.seed, early_end=config.early_end)
    recorder = RecordTrajectories(venv)
    # Seed the initial weights without touching torch's global generator.
    with torch.random.fork_rng():
        torch.manual_seed(config.seed)
        reward_model = RewardNet(
            probe.observation_space,
            probe.action_space,
            config.reward_model,
            absorbing_action=absorbing_action(probe.action_space) if env.is_generic else None,
        )
    probe.close()
    return recorder, reward_model.to(model_device(config.device))


def model_device(name: str) -> torch.device:
    """The torch device for ``name`` as SB3 resolves it ("auto" or "cuda" without a GPU: the
    CPU, with a warning), so the reward model sits where the agent does."""
    device = get_device(name)
    if name != "auto" and torch.device(name).type != device.type:
        logger.warning("device %r is not available here; using %s", name, device)
    return device


def build_loop_parts(env: EnvRef, config: LoopConfig) -> LoopParts:
    """Fresh parts for a new run of ``env``: seeded envs, reward model and agent."""
    recorder, reward_model = _environments(env, config)
    venv = LearntRewardVecEnv(recorder, reward_model)
    agent = make_agent(
        env.id,
        venv,
        seed=config.seed,
        planned_timesteps=config.agent_timesteps,
        device=config.device,
        **config.agent,
    )
    venv.discount = agent_discount(agent)
    return LoopParts(env, recorder, venv, reward_model, agent)


def load_loop_parts(env: EnvRef, config: LoopConfig, directory: Path) -> LoopParts:
    """The parts as `LoopParts.save` wrote them into ``directory``, on ``config.device``."""
    recorder, reward_model = _environments(env, config)
    weights = torch.load(directory / REWARD_MODEL_FILE, weights_only=True, map_location="cpu")
    reward_model.load_state_dict(weights)
    venv = LearntRewardVecEnv(recorder, reward_model)
    algorithm = agent_class(env.id, venv.action_space)
    agent = algorithm.load(directory / AGENT_FILE, env=venv, device=config.device)
    if isinstance(agent, OffPolicyAlgorithm):
        agent.load_replay_buffer(directory / REPLAY_BUFFER_FILE)
    venv.discount = agent_discount(agent)
    return LoopParts(env, recorder, venv, reward_model, agent)
