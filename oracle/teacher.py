"""The synthetic teacher: how a simulated person answers a query from ground-truth returns.

The paper's oracle (Appendix B.2.1) prefers fragment ``a`` with probability
``sigmoid(R_a - R_b)``. The scripted teachers of the B-Pref benchmark (Lee et al., 2021) add
noise models on top; every one is off by default, so ``Teacher()`` is the paper's oracle.

For returns ``R_a``, ``R_b`` the answer is decided in this order:

1. ``"skip"`` if ``skip_threshold`` is set and both ``R_a`` and ``R_b`` are below it (neither
   fragment shows anything worth judging);
2. ``"equal"`` if ``|R_a - R_b| < equal_threshold`` (too close to tell apart), or, with
   ``equal_ties``, if ``R_a == R_b`` exactly (the page's Equal button, where the paper's oracle
   flips a coin: on CartPole-v1, where both fragments often stay up for all their steps, those
   coin flips were 15-31% of the answers, and the reward model learnt them as differences);
3. otherwise ``"a"`` with probability ``p = sigmoid(beta * (R_a - R_b))`` and ``"b"`` otherwise,
   and then the answer is flipped with probability ``mistake_prob``, so
   ``P("a") = (1 - mistake_prob) * p + mistake_prob * (1 - p)``.

``beta = inf`` is the perfectly rational teacher (always the higher return; a coin flip on ties);
``beta = 0`` answers uniformly at random.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

Choice = Literal["a", "b", "equal", "skip"]
CHOICES: tuple[Choice, ...] = ("a", "b", "equal", "skip")


def preference_probability(beta: float, return_a: float, return_b: float) -> float:
    """``sigmoid(beta * (R_a - R_b))``, stable for large differences and for ``beta = inf``."""
    difference = return_a - return_b
    if difference == 0.0:
        return 0.5  # also keeps inf * 0 from becoming NaN
    # tanh form: no overflow for any finite or infinite argument.
    return 0.5 * (1.0 + math.tanh(0.5 * beta * difference))


@dataclass(frozen=True)
class Teacher:
    """A scripted teacher answering pairwise queries from ground-truth fragment returns.

    Attributes:
        beta: rationality; the Bernoulli parameter is ``sigmoid(beta * (R_a - R_b))``.
            ``math.inf`` always picks the higher return. Paper: 1.
        mistake_prob: probability of flipping a strict answer after it is drawn. Paper: 0.
        equal_threshold: answer ``"equal"`` when ``|R_a - R_b|`` is strictly below this.
            Paper: 0 (never).
        equal_ties: answer ``"equal"`` when the returns are exactly equal. Paper: False (a
            coin flip).
        skip_threshold: answer ``"skip"`` when both returns are strictly below this; ``None``
            never skips. Paper: ``None``.
    """

    beta: float = 1.0
    mistake_prob: float = 0.0
    equal_threshold: float = 0.0
    equal_ties: bool = False
    skip_threshold: float | None = None

    def __post_init__(self) -> None:
        if math.isnan(self.beta) or self.beta < 0:
            raise ValueError(f"beta must be a non-negative number (or inf), got {self.beta}")
        if not 0.0 <= self.mistake_prob <= 1.0:
            raise ValueError(f"mistake_prob must lie in [0, 1], got {self.mistake_prob}")
        if not math.isfinite(self.equal_threshold) or self.equal_threshold < 0:
            raise ValueError(
                f"equal_threshold must be a finite number >= 0, got {self.equal_threshold}"
            )
        if self.skip_threshold is not None and not math.isfinite(self.skip_threshold):
            raise ValueError(f"skip_threshold must be finite or None, got {self.skip_threshold}")

    def probabilities(self, return_a: float, return_b: float) -> dict[Choice, float]:
        """The exact distribution of `choose`'s answer for these two returns.

        Returns:
            A probability for each of ``"a"``, ``"b"``, ``"equal"``, ``"skip"``, summing to 1.
        """
        _check_return("return_a", return_a)
        _check_return("return_b", return_b)
        answer: dict[Choice, float] = dict.fromkeys(CHOICES, 0.0)
        skip = self.skip_threshold
        if skip is not None and return_a < skip and return_b < skip:
            answer["skip"] = 1.0
        elif abs(return_a - return_b) < self.equal_threshold or (
            self.equal_ties and return_a == return_b
        ):
            answer["equal"] = 1.0
        else:
            p = preference_probability(self.beta, return_a, return_b)
            answer["a"] = (1.0 - self.mistake_prob) * p + self.mistake_prob * (1.0 - p)
            answer["b"] = 1.0 - answer["a"]
        return answer

    def choose(self, return_a: float, return_b: float, rng: np.random.Generator) -> Choice:
        """Draw the teacher's answer to "which fragment is better?".

        Args:
            return_a: ground-truth return of fragment ``a`` (sum of its per-step rewards).
            return_b: ground-truth return of fragment ``b``.
            rng: the source of randomness (one uniform draw per call).

        Returns:
            ``"a"``, ``"b"``, ``"equal"`` or ``"skip"``.
        """
        probabilities = self.probabilities(return_a, return_b)
        draw = rng.random()
        cumulative = 0.0
        for choice in CHOICES:
            cumulative += probabilities[choice]
            if draw < cumulative:
                return choice
        # Only reachable through rounding when the last non-zero probabilities sum to ~1.
        return next(c for c in reversed(CHOICES) if probabilities[c] > 0)


def _check_return(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value}")
