"""Algorithm 1 (LEOPARD) against a `FeedbackSource`, with per-iteration reports and a hook.

The same loop runs with the in-process synthetic oracle (`oracle.synthetic`) and, in the
trainer daemon, with a source backed by the feedback server. Its environments, reward model
and agent are built outside it (`trainer.parts`) and handed in; everything else it changes is
its `LoopState`, which `state_dict` / `load_state_dict` take out and put back, so a caller can
checkpoint between any two events and resume there. ``callback(event, loop)`` is called after
every event ("random_rollouts", "preferences", "reward_model", "agent").

A ``stop`` event ends the work early with `StopRequested`: random rollouts and reward training
are simply abandoned (a resumed run repeats them), agent training stops at the next env step or
before its next gradient step and leaves a state that resumes the same agent phase where it
stopped. The episodes then in progress are not in that state (an env's state cannot be saved in
general): a resumed phase's envs start new ones, so a stop may cost it one episode per env.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from torch.utils.hooks import RemovableHandle

from trainer.agent import agent_discount
from trainer.config import LoopConfig, RewardTrainingConfig
from trainer.dataset import FeedbackDataset
from trainer.exploration import OptimisticReward, VisitNovelty, bonus_weight, member_offsets
from trainer.interrupt import StopRequested
from trainer.leopard_loss import LeopardLoss, LossFactory
from trainer.loop_state import AgentPhase, LoopState
from trainer.parts import LoopParts
from trainer.query_selection import Pair, QuerySelection, score_pairs, select_queries
from trainer.replay import relabel
from trainer.reward_net import RewardNet, TransitionReward
from trainer.reward_training import RewardTrainingResult, train_reward_model
from trainer.reward_wrapper import agent_reward_scale
from trainer.rollout import collect_trajectories
from trainer.types import DemonstrationSet, Fragment, Preference, Trajectory

LoopEvent = Literal["random_rollouts", "preferences", "reward_model", "agent"]


class RewardTrainer(Protocol):
    """TrainRewardModel for one (1-based) iteration, training ``model`` in place; it raises
    `StopRequested` between two gradient steps once ``stop`` is set. Baselines swap in another
    loss, stopping rule or schedule."""

    def __call__(
        self,
        model: RewardNet,
        dataset: FeedbackDataset,
        *,
        iteration: int,
        rng: np.random.Generator,
        stop: threading.Event | None = None,
    ) -> RewardTrainingResult: ...


def stopping_rule_trainer(
    config: RewardTrainingConfig, *, loss_factory: LossFactory = LeopardLoss
) -> RewardTrainer:
    """The paper's TrainRewardModel: `train_reward_model` with ``loss_factory`` (LEOPARD)."""

    def train(
        model: RewardNet,
        dataset: FeedbackDataset,
        *,
        iteration: int,
        rng: np.random.Generator,
        stop: threading.Event | None = None,
    ) -> RewardTrainingResult:
        return train_reward_model(
            model, dataset, rng=rng, config=config, loss_factory=loss_factory, stop=stop
        )

    return train


class FeedbackSource(Protocol):
    """Where feedback comes from: a person through the server, or a synthetic oracle."""

    def preferences(
        self, trajectories: Sequence[Trajectory], pairs: Sequence[tuple[Fragment, Fragment]]
    ) -> list[Preference]:
        """Answer comparisons of fragments of ``trajectories`` (skipped ones left out)."""
        ...

    def demonstrations(self) -> DemonstrationSet:
        """All demonstrations and rankings known now."""
        ...


@dataclass(frozen=True)
class IterationReport:
    """What one iteration of Algorithm 1 did.

    Attributes:
        iteration: 1-based.
        reward_training: the reward model's loss history and stop reason.
        agent_returns: ground-truth return of each episode the agent completed while
            training this iteration, in order.
        feedback_counts: totals so far: "preferences" (strict), "equal", "positive",
            "negative", "agent_trajectories".
        query_disagreement: the ensemble's mean disagreement over the iteration's candidate
            queries, before its reward training; None for a single model.
        reward_scale: the factor on the learnt reward the agent was paid
            (`LoopConfig.agent_reward_std`; 1: none).
    """

    iteration: int
    reward_training: RewardTrainingResult
    agent_returns: tuple[float, ...]
    feedback_counts: dict[str, int] = field(default_factory=dict)
    query_disagreement: float | None = None
    reward_scale: float = 1.0

    @property
    def agent_return_mean(self) -> float:
        """Mean of `agent_returns` (NaN when no episode finished)."""
        return float(np.mean(self.agent_returns)) if self.agent_returns else float("nan")


class StopOnEvent(BaseCallback):
    """Ends SB3 training at the next env step, or before its next gradient step, once
    ``event`` is set.

    SB3 calls callbacks only while collecting rollouts; PPO's update (epochs of minibatches
    over a whole rollout) can take seconds with none. A pre-hook on every optimiser of the
    agent raises `StopRequested` before a gradient step instead: the weights stay those of the
    last whole step, and the resumed phase starts with a new rollout (that update ran short).
    Call `remove_hooks` once ``learn`` returns or raises.
    """

    def __init__(self, event: threading.Event) -> None:
        super().__init__()
        self.event = event
        self._hooks: list[RemovableHandle] = []

    def _on_training_start(self) -> None:
        for optimizer in agent_optimizers(self.model):
            self._hooks.append(optimizer.register_step_pre_hook(self._before_gradient_step))

    def _before_gradient_step(self, *_args: object) -> None:
        if self.event.is_set():
            raise StopRequested("stopped before a gradient step of agent training")

    def _on_step(self) -> bool:
        return not self.event.is_set()

    def remove_hooks(self) -> None:
        for hook in self._hooks:
            hook.remove()
        self._hooks = []


def agent_optimizers(agent: BaseAlgorithm) -> list[torch.optim.Optimizer]:
    """Every optimiser of an SB3 agent (PPO: the policy's; SAC: actor, critic, entropy)."""
    owners: list[object] = [agent, agent.policy, *agent.policy.modules()]
    found = {
        id(value): value
        for owner in owners
        for value in vars(owner).values()
        if isinstance(value, torch.optim.Optimizer)
    }
    return list(found.values())


class LeopardLoop:
    """Algorithm 1: random rollouts, then ``iterations`` x (preferences, reward model, agent).

    Args:
        config: the loop's settings.
        source: answers preference queries and provides demonstrations.
        parts: the environments, reward model and agent it drives (`trainer.parts`).
        rng: all sampling of fragments and reward-training batches.
        reward_trainer: TrainRewardModel (default: `stopping_rule_trainer` with
            ``config.reward_training``); the baselines pass their own.
        callback: called as ``callback(event, loop)`` after each event.
        agent_callback: passed to every ``agent.learn`` (e.g. a progress bar).
        rollout_progress: called as ``rollout_progress(steps_done, steps)`` during the random
            rollouts (`trainer.rollout.collect_trajectories`).
        stop: once set, the current phase ends early with `StopRequested`.
    """

    def __init__(
        self,
        config: LoopConfig,
        source: FeedbackSource,
        parts: LoopParts,
        *,
        rng: np.random.Generator,
        reward_trainer: RewardTrainer | None = None,
        callback: Callable[[LoopEvent, LeopardLoop], None] | None = None,
        agent_callback: BaseCallback | None = None,
        rollout_progress: Callable[[int, int], None] | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self.config = config
        self.source = source
        self.parts = parts
        self.rng = rng
        self.reward_trainer = reward_trainer or stopping_rule_trainer(config.reward_training)
        self.callback = callback
        self.agent_callback = agent_callback
        self.rollout_progress = rollout_progress
        self.stop = stop or threading.Event()
        self.state = LoopState()
        self.reports: list[IterationReport] = []
        # The latest GetPreferences' selection, for a source that publishes its scores.
        self.query_selection: QuerySelection | None = None

    # -- state -------------------------------------------------------------------------------

    @property
    def iteration(self) -> int:
        """The current iteration: 0 until the first one starts, then 1..iterations."""
        return self.state.iteration

    @property
    def pool(self) -> list[Trajectory]:
        """``D_agent``: every agent trajectory the preferences so far could draw from."""
        return self.state.pool

    @property
    def new_trajectories(self) -> list[Trajectory]:
        """The latest phase's rollouts, not yet in the pool."""
        return self.state.new_trajectories

    def state_dict(self) -> LoopState:
        """Everything the loop changes as it runs apart from the parts' models (a copy)."""
        return self.state.copy(rng_state=dict(self.rng.bit_generator.state))

    def load_state_dict(self, state: LoopState) -> None:
        """Continue from ``state`` (the parts must be those it was saved with)."""
        self.state = state.copy()
        self.rng.bit_generator.state = dict(state.rng_state)

    # -- Algorithm 1 -------------------------------------------------------------------------

    def _notify(self, event: LoopEvent) -> None:
        if self.callback is not None:
            self.callback(event, self)

    def start(self) -> None:
        """RandomRollouts: the first phase of rollout steps, with uniformly random actions
        (or, with ``first_phase = "novelty"``, the agent trained on novelty alone)."""
        steps = self.config.steps_per_iteration
        venv = self.parts.venv
        if self.config.query_selection == "rarity":
            _require_discrete(venv.observation_space, "query_selection 'rarity'")
        if self.config.first_phase == "novelty":
            episodes = self._novelty_phase(steps)
        else:
            episodes = collect_trajectories(
                venv, None, steps, rng=self.rng, stop=self.stop, progress=self.rollout_progress
            )
            self.parts.recorder.pop_completed()  # the same episodes, already returned above
        self.state.new_trajectories = episodes
        self.state.started = True
        self._notify("random_rollouts")

    def _novelty_phase(self, steps: int) -> list[Trajectory]:
        """The agent's first ``steps`` steps, paid `VisitNovelty`; its completed episodes."""
        space = _require_discrete(self.parts.venv.observation_space, "first_phase 'novelty'")
        self.parts.venv.set_reward_model(VisitNovelty(int(space.n), int(space.start)))
        self.parts.venv.reward_scale = 1.0
        self._learn(self.parts.agent.num_timesteps + steps, "novelty steps")
        return self.parts.recorder.pop_completed()

    def score_pairs(self, pool: Sequence[Trajectory], pairs: Sequence[Pair]) -> list[float]:
        """Scores of ``pairs`` of fragments of ``pool`` by the newest reward model, under the
        configured (scored) query selection."""
        strategy, beta = self.config.query_selection, self.config.reward_training.beta_preferences
        model = self.parts.reward_model
        return score_pairs(strategy, model, pool, pairs, beta=beta).tolist()

    def _ask_preferences(self) -> float | None:
        """GetPreferences; returns the ensemble's disagreement over the candidates."""
        pool = self.state.pool + self.state.new_trajectories
        self.query_selection = None
        if self.config.queries_per_iteration:
            self.query_selection = select_queries(
                self.config,
                self.parts.reward_model,
                pool,
                n_newest=len(self.state.new_trajectories),
                rng=self.rng,
                cap_repeated_tails=self.parts.env.is_generic,
            )
            pairs = self.query_selection.pairs
            self.state.preferences += self.source.preferences(pool, pairs)
        # The newest rollouts come from the previous phase (0: the random rollouts).
        self.state.pool_iterations += [self.iteration - 1] * len(self.state.new_trajectories)
        self.state.pool, self.state.new_trajectories = pool, []
        self._notify("preferences")
        return None if self.query_selection is None else self.query_selection.disagreement

    def _dataset(self, demos: DemonstrationSet) -> FeedbackDataset:
        return FeedbackDataset(
            agent=tuple(self.state.pool),
            preferences=tuple(self.state.preferences),
            positives=demos.positives,
            negatives=demos.negatives,
            positive_ranking=demos.positive_ranking,
            negative_ranking=demos.negative_ranking,
            agent_iterations=tuple(self.state.pool_iterations),
        )

    def _counts(self, demos: DemonstrationSet) -> dict[str, int]:
        preferences = self.state.preferences
        strict = sum(p.is_strict for p in preferences)
        return {
            "preferences": strict,
            "equal": len(preferences) - strict,
            "positive": len(demos.positives),
            "negative": len(demos.negatives),
            "agent_trajectories": len(self.state.pool),
        }

    def _learn_reward(self) -> AgentPhase:
        """GetPreferences and TrainRewardModel; the agent phase that follows them."""
        disagreement = self._ask_preferences()
        demos = self.source.demonstrations()
        training = self.reward_trainer(
            self.parts.reward_model,
            self._dataset(demos),
            iteration=self.iteration,
            rng=self.rng,
            stop=self.stop,
        )
        self._notify("reward_model")
        target = self.parts.agent.num_timesteps + self.config.steps_per_iteration
        return AgentPhase(
            target,
            training,
            self._counts(demos),
            query_disagreement=disagreement,
            reward_scale=self._reward_scale(),
        )

    def newest_rollouts(self) -> list[Trajectory]:
        """The rollouts of the phase before this iteration."""
        newest = self.iteration - 1
        return [
            t for t, i in zip(self.pool, self.state.pool_iterations, strict=True) if i == newest
        ]

    def _reward_scale(self) -> float:
        """`LoopConfig.agent_reward_std`'s factor, over the newest rollouts."""
        if self.config.agent_reward_std is None:
            return 1.0
        rollouts = self.newest_rollouts()
        return agent_reward_scale(self.parts.reward_model, rollouts, self.config.agent_reward_std)

    def paid_reward(self) -> TransitionReward:
        """What the agent is paid this iteration: the learnt reward, plus the exploration
        bonus while `LoopConfig.exploration_bonus` is on (a function of the iteration, the
        model and the pool, so a resumed phase pays as it did)."""
        config, model = self.config, self.parts.reward_model
        if config.exploration_bonus == 0:
            return model
        weight = bonus_weight(config.exploration_bonus, config.exploration_decay, self.iteration)
        return OptimisticReward(model, weight, member_offsets(model, self.newest_rollouts()))

    def _train_agent(self, phase: AgentPhase) -> None:
        """TrainAgent up to the phase's target step count, or until ``stop``."""
        agent, paid = self.parts.agent, self.paid_reward()
        self.parts.venv.set_reward_model(paid)
        self.parts.venv.reward_scale = phase.reward_scale
        if isinstance(agent, OffPolicyAlgorithm):  # its stored rewards are the old model's
            relabel(agent, paid, agent_discount(agent), scale=phase.reward_scale)
        try:
            self._learn(phase.target_timesteps, f"agent steps in iteration {self.iteration}")
        finally:  # also when a stop interrupted a gradient step: keep its episodes
            phase.episodes += self.parts.recorder.pop_completed()

    def _learn(self, target_timesteps: int, steps_named: str) -> None:
        """Train the agent until its ``num_timesteps`` reaches the target; `StopRequested`
        (naming the steps as ``steps_named``) if ``stop`` ended it before."""
        agent = self.parts.agent
        remaining = target_timesteps - agent.num_timesteps
        if remaining > 0:
            stopper = StopOnEvent(self.stop)
            callbacks: list[BaseCallback] = [stopper]
            if self.agent_callback is not None:
                callbacks.append(self.agent_callback)
            try:
                agent.learn(remaining, callback=CallbackList(callbacks), reset_num_timesteps=False)
            finally:
                stopper.remove_hooks()
        if agent.num_timesteps < target_timesteps:
            raise StopRequested(
                f"stopped after {agent.num_timesteps} of {target_timesteps} {steps_named}"
            )

    def iterate(self) -> IterationReport:
        """One iteration: GetPreferences, TrainRewardModel, TrainAgent (or the rest of one
        whose agent training was stopped part way)."""
        if not self.state.started:
            raise RuntimeError("call start() (random rollouts) before the first iteration")
        if self.state.agent_phase is None:
            self.state.iteration += 1
            self.state.agent_phase = self._learn_reward()
        phase = self.state.agent_phase
        self._train_agent(phase)
        self.state.agent_phase = None
        self.state.new_trajectories = phase.episodes
        report = IterationReport(
            iteration=self.iteration,
            reward_training=phase.reward_training,
            agent_returns=tuple(t.true_return for t in phase.episodes),
            feedback_counts=phase.feedback_counts,
            query_disagreement=phase.query_disagreement,
            reward_scale=phase.reward_scale,
        )
        self.reports.append(report)
        self._notify("agent")
        return report

    def run(self) -> list[IterationReport]:
        """The rest of Algorithm 1 (all of it for a new loop); one report per iteration run."""
        if not self.state.started:
            self.start()
        while self.iteration < self.config.iterations or self.state.agent_phase is not None:
            self.iterate()
        return self.reports


def _require_discrete(space: gym.Space[Any], setting: str) -> gym.spaces.Discrete:
    """``space``, if Discrete; a setting that counts visits of observations needs it."""
    if not isinstance(space, gym.spaces.Discrete):
        raise ValueError(
            f"{setting} counts visits of Discrete observations; this env's are "
            f"{type(space).__name__}"
        )
    return space
