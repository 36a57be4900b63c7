"""Configuration of the reward model, its training and the LEOPARD loop, with documented defaults.

Every setting has one name, used alike by the command-line flag (``--rollout-steps``), the
trainer's TOML/YAML key (``rollout_steps``), a benchmark job file and the field below. The models
are pydantic with ``extra="forbid"`` and strict types, so an unknown or mistyped key fails
with one line naming it (`parse_config`).

The paper leaves the reward network, learning rate, rationality coefficients, smoothness weight
and batch sizes open; the defaults below are what this project chose (README "Reward learning").
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

TransitionInput = Literal["obs", "act", "next_obs"]
QueryStrategy = Literal["newest", "uniform", "disagreement", "entropy", "rarity"]
EarlyEnd = Literal["tail_reward", "absorb"]
FirstPhase = Literal["random", "novelty"]
EARLY_ENDS: tuple[EarlyEnd, ...] = ("tail_reward", "absorb")
TRANSITION_INPUTS: tuple[TransitionInput, ...] = ("obs", "act", "next_obs")

PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
PositiveInt = Annotated[int, Field(ge=1)]
Fraction = Annotated[float, Field(ge=0, le=1)]

ConfigT = TypeVar("ConfigT", bound=BaseModel)


class ConfigError(ValueError):
    """The configuration is unusable; the message is one line naming the key and the problem."""


class StrictConfig(BaseModel):
    """Frozen, strictly typed, no unknown keys: the base of every configuration model."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True)


class RewardNetConfig(StrictConfig):
    """The MLP ``R(s, a, s')``.

    Attributes:
        hidden_sizes: widths of the hidden layers.
        inputs: which parts of a transition the network sees, a non-empty subset of
            ``("obs", "act", "next_obs")`` (state only: ``("next_obs",)``).
        activation: hidden-layer nonlinearity.
        normalize_observations: standardise Box observations with running statistics of the
            data the model is trained on (Discrete observations are one-hot instead).
        ensemble_size: K members, each trained on its own bootstrap of the feedback, run in
            one batched forward pass; the reward is their mean. 1: a single model.
        prior_scale: not the paper's (randomised prior functions, Osband et al., 2018): each
            member adds this times a fixed random MLP of its own shape, drawn at construction
            and never trained, so the members keep apart where the feedback says nothing and
            their spread measures what it does not cover. Needs ``ensemble_size >= 2``.
            0 (the default): none.
    """

    # TOML and YAML only have lists: tuples are accepted from them.
    hidden_sizes: Annotated[tuple[PositiveInt, ...], Field(strict=False)] = (64, 64)
    inputs: Annotated[tuple[TransitionInput, ...], Field(strict=False, min_length=1)] = (
        TRANSITION_INPUTS
    )
    activation: Literal["relu", "tanh", "leaky_relu"] = "leaky_relu"
    normalize_observations: bool = True
    ensemble_size: PositiveInt = 1
    prior_scale: NonNegativeFloat = 0.0

    @model_validator(mode="after")
    def _distinct_inputs(self) -> RewardNetConfig:
        if len(set(self.inputs)) != len(self.inputs):
            raise ValueError(f"inputs repeat a name: {list(self.inputs)}")
        return self

    @model_validator(mode="after")
    def _prior_has_members(self) -> RewardNetConfig:
        if self.prior_scale > 0 and self.ensemble_size < 2:
            raise ValueError(
                f"prior_scale needs ensemble_size >= 2 (members to keep apart), "
                f"got {self.ensemble_size}"
            )
        return self


class RewardTrainingConfig(StrictConfig):
    """TrainRewardModel (paper App. B.1).

    Attributes:
        learning_rate, weight_decay: AdamW settings.
        batch_positive, batch_negative, batch_agent, batch_preferences: independent batch
            sizes per data source (demonstrations and agent trajectories are full trajectories).
        beta_demonstrations, beta_preferences: rationality of each feedback type (the
            paper gives no values; CliffWalking's benchmark uses 0.1 for demonstrations, see
            `trainer.envs.defaults.CLIFF_WALKING_REWARD_TRAINING`).
        smoothness_weight: weight of the smoothness loss (App. B.1.3).
        split_demonstrations: use the CliffWalking split of the demonstration order.
        tolerance, patience: stop once the loss changed by less than ``tolerance`` times the
            previous loss ``patience`` times in a row (App. B.1.2).
        convergence_window: the loss that rule watches is the mean minibatch loss over this
            many consecutive steps (see `trainer.reward_training.ConvergenceRule`). The default
            1 is the literal per-step reading; it usually stops after 4-12 steps. Windows of 16
            train 64-144 steps, but scored worse on CliffWalking in our trials (README).
        max_epochs_smallest: hard cap in epochs of the smallest data source.
        agent_below_positives_until: order the positive demonstrations above only the agent
            trajectories collected up to this iteration (0: the random rollouts), not above
            later ones: a remedy, within RRPO, for demonstrations the agent may come to outscore
            (ours, issue 21). None: above every agent trajectory, the paper's order.
    """

    learning_rate: PositiveFloat = 3e-3
    weight_decay: NonNegativeFloat = 1e-2
    batch_positive: PositiveInt = 8
    batch_negative: PositiveInt = 8
    batch_agent: PositiveInt = 32
    batch_preferences: PositiveInt = 64
    beta_demonstrations: PositiveFloat = 1.0
    beta_preferences: PositiveFloat = 1.0
    smoothness_weight: NonNegativeFloat = 1.0
    split_demonstrations: bool = False
    tolerance: PositiveFloat = 0.1
    patience: PositiveInt = 3
    convergence_window: PositiveInt = 1
    max_epochs_smallest: PositiveInt = 256
    agent_below_positives_until: Annotated[int, Field(ge=0)] | None = None


class LoopConfig(StrictConfig):
    """Algorithm 1.

    Attributes:
        seed: seeds the environments, the agent and the reward model's initial weights.
        iterations: ``n_iters`` (8 in the paper).
        rollout_steps: ``n_rollout-steps``, split evenly over ``iterations + 1`` phases (the
            first is random rollouts).
        queries_per_iteration: preference queries asked per iteration (``n_prefs / n_iters``).
        fragment_length: length of each fragment in a preference query.
        newest_fraction: chance that a fragment is drawn from the newest trajectories rather
            than from the whole pool (the bias of GetPreferences).
        query_selection: which pairs are asked (`trainer.query_selection`): "newest" (random
            pairs biased by ``newest_fraction``), "uniform" (random pairs of the whole pool),
            "disagreement" (the candidates whose preference probability the ensemble members
            disagree on most; needs ``reward_model.ensemble_size >= 2``), "entropy" (the
            candidates whose mean preference probability is nearest 1/2), "rarity" (not in
            the literature we know of: ``rare_fraction`` of the queries hold the pool's rarest
            fragments, `trainer.rarity`, the rest by "disagreement"; Discrete observations
            and ``reward_model.ensemble_size >= 2``).
        rare_fraction: the share of each iteration's queries that "rarity" gives to the rarest
            fragments, each against a uniformly drawn one.
        candidate_factor: "disagreement" and "entropy" score this many times
            ``queries_per_iteration`` uniformly drawn candidate pairs and ask the best.
        n_envs: parallel environments; None takes the zoo's setting (1 when it has none).
        early_end: how the agent meets an early end of an env beyond the paper's five (whose
            episodes last a fixed horizon, the end absorbing; `trainer.envs.generic`; the
            paper's envs ignore it): "tail_reward" ends the agent's episode at the real
            termination and pays there the learnt reward of the absorbed steps left to the
            horizon, discounted (`trainer.reward_wrapper`), while the recorded trajectory is
            padded to the horizon; "absorb" has the agent step through the absorbing state.
        agent_reward_std: not the paper's (Christiano et al., 2017, normalise the learnt reward
            to a constant standard deviation): after each reward-model fit the agent is paid
            the learnt reward times the factor that gives it this per-step standard deviation
            over the newest rollouts (`trainer.reward_wrapper.agent_reward_scale`). A positive
            factor leaves the learnt reward's best policy as it is; it sets the reward's scale
            against SAC's entropy bonus, which the fit leaves arbitrary. None (the default, the
            paper): the learnt reward as it is.
        exploration_bonus: not the paper's (RUNE, Liang et al., 2022; `trainer.exploration`):
            in iteration i the agent is paid the ensemble's mean reward plus
            ``exploration_bonus * exploration_decay ** (i - 1)`` times the spread of its
            centred members, so it seeks what the feedback has not pinned down; needs
            ``reward_model.ensemble_size >= 2``. 0 (the default): the mean alone.
        exploration_decay: the bonus's factor from one iteration to the next.
        first_phase: how the first phase of rollout steps is spent: "random" (the paper's
            RandomRollouts) or "novelty" (not the paper's; PEBBLE's unsupervised pre-training,
            Lee et al., 2021: the agent trains on a count-based novelty reward,
            `trainer.exploration.VisitNovelty`, and its episodes are the first pool; Discrete
            observations only).
        device: torch device of the reward model and the agent ("cpu", "cuda", "auto").
        agent: keyword arguments for the SB3 constructor, over the zoo's.
        reward_model, reward_training: the reward model and its training.
    """

    seed: int = 0
    iterations: PositiveInt = 8
    rollout_steps: PositiveInt = 256_000
    queries_per_iteration: Annotated[int, Field(ge=0)] = 32
    fragment_length: PositiveInt = 16
    newest_fraction: Fraction = 0.5
    query_selection: QueryStrategy = "newest"
    rare_fraction: Fraction = 0.25
    candidate_factor: PositiveInt = 8
    n_envs: PositiveInt | None = None
    early_end: EarlyEnd = "tail_reward"
    agent_reward_std: PositiveFloat | None = None
    exploration_bonus: NonNegativeFloat = 0.0
    exploration_decay: Fraction = 0.5
    first_phase: FirstPhase = "random"
    device: str = "cpu"
    agent: dict[str, Any] = Field(default_factory=dict)
    reward_model: RewardNetConfig = RewardNetConfig()
    reward_training: RewardTrainingConfig = RewardTrainingConfig()

    @model_validator(mode="after")
    def _budget_splits(self) -> LoopConfig:
        if self.rollout_steps < self.iterations + 1:
            raise ValueError(
                f"rollout_steps ({self.rollout_steps}) must cover iterations + 1 = "
                f"{self.iterations + 1} phases"
            )
        return self

    @model_validator(mode="after")
    def _ensemble_uses_have_members(self) -> LoopConfig:
        members = self.reward_model.ensemble_size
        if self.query_selection in ("disagreement", "rarity") and members < 2:
            raise ValueError(
                f"query_selection {self.query_selection!r} needs reward_model.ensemble_size >= 2 "
                f"(members to disagree), got {members}"
            )
        if self.exploration_bonus > 0 and members < 2:
            raise ValueError(
                "exploration_bonus needs reward_model.ensemble_size >= 2 "
                f"(members whose spread it pays), got {members}"
            )
        return self

    @property
    def steps_per_iteration(self) -> int:
        """Rollout steps per phase: ``floor(n_rollout-steps / (n_iters + 1))``."""
        return self.rollout_steps // (self.iterations + 1)

    @property
    def agent_timesteps(self) -> int:
        """The agent's steps over all its phases (the random first phase is not its)."""
        return self.iterations * self.steps_per_iteration


# -- reading configurations ----------------------------------------------------------------


def _known_keys(model: type[BaseModel], location: Sequence[int | str]) -> list[str]:
    """The keys of the (nested) model table that ``location`` points into."""
    for part in location:
        field = model.model_fields.get(str(part))
        annotation = None if field is None else field.annotation
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return []
        model = annotation
    return sorted(model.model_fields)


def describe_errors(error: ValidationError, model: type[BaseModel]) -> str:
    """A pydantic error as one line: ``key: problem`` for each of the first three problems."""
    problems = []
    for item in error.errors(include_url=False)[:3]:
        location = [part for part in item["loc"] if part != "__root__"]
        key = ".".join(str(part) for part in location)
        if item["type"] == "extra_forbidden":
            known = ", ".join(_known_keys(model, location[:-1]))
            problems.append(f"unknown key {key!r} (known keys: {known})")
        else:
            message = item["msg"].removeprefix("Value error, ")
            problems.append(f"{key}: {message}" if key else message)
    return "; ".join(problems)


def parse_config(model: type[ConfigT], values: Mapping[str, Any], *, where: str) -> ConfigT:
    """Validate ``values`` as ``model``.

    Raises:
        ConfigError: ``"<where>: <key>: <problem>"`` on one line.
    """
    try:
        return model.model_validate(dict(values))
    except ValidationError as error:
        raise ConfigError(f"{where}: {describe_errors(error, model)}") from None


def read_config_file(path: Path) -> dict[str, Any]:
    """Parse a TOML (``.toml``) or YAML (``.yaml``/``.yml``) file into a mapping."""
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist")
    text = path.read_text()
    try:
        if path.suffix == ".toml":
            data: Any = tomllib.loads(text)
        elif path.suffix in (".yaml", ".yml"):
            data = yaml.safe_load(text) or {}
        else:
            raise ConfigError(f"config file {path}: use a .toml, .yaml or .yml file")
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as error:
        first_line = str(error).splitlines()[0]
        raise ConfigError(f"config file {path} is not valid: {first_line}") from error
    if not isinstance(data, dict):
        raise ConfigError(f"config file {path}: the top level must be a table of keys")
    return data


def merge_tables(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    """``top`` over ``base``; a table present in both is merged key by key (recursively)."""
    merged = dict(base)
    for key, value in top.items():
        below = merged.get(key)
        if isinstance(below, Mapping) and isinstance(value, Mapping):
            value = merge_tables(below, value)
        merged[key] = value
    return merged


def parse_assignments(specs: Sequence[str], *, flag: str) -> dict[str, Any]:
    """``KEY=VALUE`` strings as a mapping; each VALUE is read as YAML (``1``, ``0.1``,
    ``true``, ``[8, 8]``, a bare word is a string), so the model checks its type."""
    parsed: dict[str, Any] = {}
    for spec in specs:
        key, sep, text = spec.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(f"{flag} takes KEY=VALUE, got {spec!r}")
        try:
            parsed[key] = yaml.safe_load(text.strip())
        except yaml.YAMLError:
            raise ConfigError(f"{flag} {key}: cannot read the value {text!r}") from None
    return parsed
