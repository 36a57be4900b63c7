"""The method registry: each benchmark method as a loss, a feedback mix and an epoch setting.

Feedback amounts follow the paper (Section 4.1 and its footnote): each env has a maximum number
of preferences and of demonstrations, the amounts with which LEOPARD "performs moderately well"
on a single feedback type; a method using several types gets an equal share of each maximum
(50/50 for two types, a third each for three). Negative demonstrations share the positive
maximum, which the paper does not state separately.

Not the paper's either: the active-query rows (issue 22), ``leopard-prefs-<strategy>`` and
``leopard-prefs-pos-<strategy>``, train an ensemble of `ACTIVE_ENSEMBLE` members and ask the
queries that the strategy picks (`trainer.query_selection`); all of them use the same ensemble,
so within the group only the query selection differs (``leopard-prefs`` is the single model).

Nor the ``-explore`` rows (``leopard-prefs-disagreement-explore`` ...): an active-query row whose
agent is also paid an exploration bonus, the ensemble's spread (`trainer.exploration`), with
weight `EXPLORATION_BONUS` in the first iteration, halved in each one after. The
``-prior-explore`` rows add random prior functions of scale `PRIOR_SCALE` to the members
(`trainer.config.RewardNetConfig.prior_scale`), so that their spread, which the bonus pays and
``disagreement`` scores, grows where the feedback does not reach. The ``-novelty`` rows spend
the first phase of rollout steps as PEBBLE does (Lee et al., 2021): the agent trains on a
count-based novelty reward instead of acting at random, so that the first pool of fragments
covers more of the state space (`trainer.config.LoopConfig.first_phase`).

Nor the ``-scaled`` rows (``leopard-prefs-pos-scaled``, ``ailp-scaled`` ...): the method with the
agent paid the learnt reward rescaled to a per-step spread of `AGENT_REWARD_STD` after each fit
(`trainer.config.LoopConfig.agent_reward_std`).

Nor ``ailp-ensemble``: AILP's loss on the same reward ensemble as ``leopard-prefs-pos-newest``
(each member on its bootstrap, the agent paid their mean), so that the ensemble's gain is
measured for both losses.

One row is not a method of the paper: ``true-reward`` trains the same agent on the env's own
reward with no feedback (`trainer.bench.reference`), the reference the others are read against.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from trainer.config import FirstPhase, QueryStrategy

# "true-reward": no reward model at all, the agent learns from the env's reward.
LossFamily = Literal["leopard", "rlhf", "deepirl", "deepirl-rlhf", "ailp", "true-reward"]
EPOCH_SETTINGS: tuple[int, ...] = (1, 2, 4, 8)


@dataclass(frozen=True)
class FeedbackMix:
    """Which feedback types a method uses; amounts are equal shares of each type's maximum."""

    preferences: bool = False
    positive: bool = False
    negative: bool = False

    @property
    def n_types(self) -> int:
        return sum((self.preferences, self.positive, self.negative))

    @property
    def share(self) -> float:
        """Fraction of each maximum given to every type used (0 for no feedback)."""
        return 1.0 / self.n_types if self.n_types else 0.0


@dataclass(frozen=True)
class FeedbackAmounts:
    """How much feedback one run gets over all its iterations."""

    n_prefs: int
    n_pos_demos: int
    n_neg_demos: int

    def __post_init__(self) -> None:
        for name in ("n_prefs", "n_pos_demos", "n_neg_demos"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class Method:
    """One row of the paper's tables.

    Attributes:
        name: registry key, e.g. ``leopard-prefs-pos`` or ``deepirl-rlhf-e4``.
        loss: loss family the reward model is trained with.
        mix: feedback types it uses.
        epochs: reward-model epochs per iteration, or None for the paper's dynamic stopping.
        label: how the tables name it.
        reward_training: reward-training settings this method changes (over the env's and the
            sweep's), e.g. a remedy for imperfect demonstrations.
        query_selection: the loop's ``query_selection`` (which pairs are asked).
        ensemble_size: the reward model's ``ensemble_size`` (members).
        agent_reward_std: the loop's ``agent_reward_std`` (None: the learnt reward as it is).
        exploration_bonus: the loop's ``exploration_bonus`` (0: none).
        prior_scale: the reward model's ``prior_scale`` (0: no random priors).
        first_phase: the loop's ``first_phase`` ("random": the paper's random rollouts).
    """

    name: str
    loss: LossFamily
    mix: FeedbackMix
    epochs: int | None
    label: str
    reward_training: Mapping[str, Any] = field(default_factory=dict)
    query_selection: QueryStrategy = "newest"
    ensemble_size: int = 1
    agent_reward_std: float | None = None
    exploration_bonus: float = 0.0
    prior_scale: float = 0.0
    first_phase: FirstPhase = "random"

    def __post_init__(self) -> None:
        if self.epochs is not None and self.epochs < 1:
            raise ValueError(f"epochs must be >= 1 or None (dynamic), got {self.epochs}")
        if self.loss == "deepirl" and self.epochs is None:
            # The MaxEnt loss is unbounded below, so "train to convergence" never stops.
            raise ValueError("DeepIRL needs a fixed number of epochs per iteration")
        learns_reward = self.loss != "true-reward"
        if learns_reward != bool(self.mix.n_types):
            raise ValueError(
                "a method that learns a reward model needs at least one feedback type, "
                "and RL on the true reward takes none"
            )

    @property
    def epochs_label(self) -> str:
        """The tables' "RM epochs per iter" column."""
        if self.loss == "true-reward":
            return "no reward model"
        return "Dynamic" if self.epochs is None else str(self.epochs)

    def amounts(self, *, max_prefs: int, max_demos: int) -> FeedbackAmounts:
        """Feedback amounts for an env whose single-type maxima are given.

        Every type used gets at least one item, so a small maximum split three ways still
        contributes.
        """
        if max_prefs < 1 or max_demos < 1:
            raise ValueError(f"maxima must be >= 1, got prefs={max_prefs}, demos={max_demos}")
        share = self.mix.share

        def part(used: bool, maximum: int) -> int:
            return max(1, round(share * maximum)) if used else 0

        return FeedbackAmounts(
            n_prefs=part(self.mix.preferences, max_prefs),
            n_pos_demos=part(self.mix.positive, max_demos),
            n_neg_demos=part(self.mix.negative, max_demos),
        )


EARLY: Mapping[str, Any] = {"agent_below_positives_until": 1}
# The "-scaled" rows' agent_reward_std, fixed before any of them ran: unit per-step spread, the
# scale of the MuJoCo envs' true rewards over random rollouts (Ant 0.67).
AGENT_REWARD_STD = 1.0
# The ensemble with the paper's queries is scaled too (issue 21): it is LEOPARD's best
# paper-literal CliffWalking row, and the MuJoCo envs need the scale; so is AILP's ensemble.
SCALED_BASES = (
    "leopard-prefs",
    "leopard-pos",
    "leopard-prefs-pos",
    "leopard-prefs-pos-newest",
    "ailp",
    "ailp-pos",
    "ailp-ensemble",
)
ACTIVE_ENSEMBLE = 5  # members of the active-query rows' reward model
ACTIVE_STRATEGIES: tuple[QueryStrategy, ...] = get_args(QueryStrategy)
# The "-explore" rows' exploration bonus, fixed before any of them ran: one standard deviation
# of the members in the first iteration (optimism of one sigma), halved in each iteration after
# (the loop's default decay), so the last agent phases pay almost the mean alone.
EXPLORATION_BONUS = 1.0
# The "-prior-explore" rows' random priors (`trainer.config.RewardNetConfig.prior_scale`), fixed
# before any of them ran, from the scale of the model's outputs on CliffWalking: a freshly drawn
# member varies by 0.012 over the transitions, the learnt reward by 0.13 after the first fit
# (seed 0), so 10 puts the priors on the scale of the reward they are to keep apart.
PRIOR_SCALE = 10.0
# Each active row's variants: name suffix -> (label addition, the Method fields it sets).
ACTIVE_VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "": ("", {}),
    "-explore": (", exploration bonus", {"exploration_bonus": EXPLORATION_BONUS}),
    "-prior-explore": (
        ", random priors, exploration bonus",
        {"exploration_bonus": EXPLORATION_BONUS, "prior_scale": PRIOR_SCALE},
    ),
    "-novelty": (", novelty first phase", {"first_phase": "novelty"}),
}

NO_FEEDBACK = FeedbackMix()
PREFS = FeedbackMix(preferences=True)
POS = FeedbackMix(positive=True)
PREFS_POS = FeedbackMix(preferences=True, positive=True)
POS_NEG = FeedbackMix(positive=True, negative=True)
ALL = FeedbackMix(preferences=True, positive=True, negative=True)


def _registry() -> dict[str, Method]:
    methods = [
        Method("leopard-prefs", "leopard", PREFS, None, "Preferences"),
        Method("leopard-pos", "leopard", POS, None, "Positive demonstrations"),
        Method("leopard-prefs-pos", "leopard", PREFS_POS, None, "Preferences and positive demos"),
        Method("leopard-pos-neg", "leopard", POS_NEG, None, "Positive and negative demos"),
        Method("leopard-all", "leopard", ALL, None, "Prefs, pos and neg demos"),
        Method("rlhf", "rlhf", PREFS, None, "RLHF"),
        Method("ailp", "ailp", PREFS_POS, None, "AILP"),
        Method("ailp-pos", "ailp", POS, None, "AILP"),
        # Not AILP's: its loss on the reward ensemble of LEOPARD's ensemble rows (the paper's
        # queries), so the two compare like for like (issue 21).
        Method(
            "ailp-ensemble",
            "ailp",
            PREFS_POS,
            None,
            f"AILP, ensemble of {ACTIVE_ENSEMBLE} (ours)",
            ensemble_size=ACTIVE_ENSEMBLE,
        ),
        # Not the paper's: positives ordered above the agent trajectories of the random
        # rollouts and the first iteration only (the value 1 was fixed before any run), for
        # demonstrations the agent may outgrow (issue 21).
        Method(
            "leopard-prefs-pos-early",
            "leopard",
            PREFS_POS,
            None,
            "LEOPARD, demos above early agents (ours)",
            EARLY,
        ),
        Method(
            "leopard-pos-early",
            "leopard",
            POS,
            None,
            "LEOPARD, demos above early agents (ours)",
            EARLY,
        ),
        Method("true-reward", "true-reward", NO_FEEDBACK, None, "RL on the true reward"),
    ]
    for strategy in ACTIVE_STRATEGIES:
        for stem, mix, feedback in (
            ("prefs", PREFS, "Preferences"),
            ("prefs-pos", PREFS_POS, "Preferences and positive demos"),
        ):
            queries = f"{feedback}, ensemble of {ACTIVE_ENSEMBLE}, {strategy} queries"
            methods += [
                Method(
                    f"leopard-{stem}-{strategy}{suffix}",
                    "leopard",
                    mix,
                    None,
                    f"{queries}{extra} (ours)",
                    query_selection=strategy,
                    ensemble_size=ACTIVE_ENSEMBLE,
                    **fields,
                )
                for suffix, (extra, fields) in ACTIVE_VARIANTS.items()
            ]
    for epochs in EPOCH_SETTINGS:
        methods += [
            Method(f"deepirl-e{epochs}", "deepirl", POS, epochs, "DeepIRL"),
            Method(
                f"deepirl-rlhf-e{epochs}", "deepirl-rlhf", PREFS_POS, epochs, "DeepIRL then RLHF"
            ),
            Method(f"ailp-e{epochs}", "ailp", PREFS_POS, epochs, "AILP"),
            Method(f"ailp-pos-e{epochs}", "ailp", POS, epochs, "AILP"),
        ]
    methods += [_scaled(m) for m in methods if m.name in SCALED_BASES or "deepirl-rlhf" in m.name]
    return {method.name: method for method in methods}


def _scaled(method: Method) -> Method:
    """``method`` with the agent paid the learnt reward at unit spread (not the paper's)."""
    return dataclasses.replace(
        method,
        name=f"{method.name}-scaled",
        label=f"{method.label}, learnt reward scaled (ours)",
        agent_reward_std=AGENT_REWARD_STD,
    )


METHODS: dict[str, Method] = _registry()


def get_method(name: str) -> Method:
    """Look a method up by name; an unknown name raises ValueError listing the known ones."""
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"unknown method {name!r}; known methods: {', '.join(METHODS)}") from None


def parse_methods(spec: str) -> list[Method]:
    """Parse a comma-separated ``--methods`` value, keeping order and dropping repeats."""
    names = [part.strip() for part in spec.split(",") if part.strip()]
    if not names:
        raise ValueError("--methods needs at least one method name")
    return [get_method(name) for name in dict.fromkeys(names)]
