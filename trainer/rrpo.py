"""Reward-rational partial orderings (RRPO): the orders and their negative log-likelihood.

Paper, Section 3.1: each order ``<_j`` (rationality ``beta_j``) contributes, for every fragment
``i`` with something below it,

    logsumexp({beta_j R_i} ∪ {beta_j R_k : k <_j i}) - beta_j R_i,

and zero for a fragment with nothing below it. Orders are stacked into dense boolean "below"
masks over their own support (the fragments they mention), grouped by support size, so the
loss is one masked logsumexp per group: memory grows with the square of the number of
fragments an order relates, never with the number of transitions. A loss that sees many
batches of one dataset builds its orders once: `SlotOrders` holds them closed over the
dataset, and each batch takes its items' rows and columns.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from trainer.types import Ranking


def _transitive_closure(pairs: np.ndarray) -> np.ndarray:
    """Close ``[p, 2]`` (lower, higher) pairs; raises ValueError on a cycle."""
    support, compact = np.unique(pairs, return_inverse=True)
    compact = compact.reshape(pairs.shape)
    size = len(support)
    reach = np.zeros((size, size), dtype=bool)
    reach[compact[:, 0], compact[:, 1]] = True
    # Repeated squaring reaches the fixpoint in log2(size) matrix products.
    while True:
        widened = reach | ((reach.astype(np.float32) @ reach.astype(np.float32)) > 0)
        if np.array_equal(widened, reach):
            break
        reach = widened
    on_cycle = np.flatnonzero(np.diag(reach))
    if on_cycle.size:
        members = [int(i) for i in support[on_cycle]]
        raise ValueError(f"partial order has a cycle through fragments {members}")
    lower, higher = np.nonzero(reach)
    return np.stack([support[lower], support[higher]], axis=1)


@dataclass(frozen=True)
class PartialOrder:
    """A strict partial order over fragment indices, with its rationality coefficient.

    Attributes:
        pairs: ``(lower, higher)`` index pairs; stored transitively closed and sorted.
        beta: rationality ``beta_j > 0`` (larger means the feedback is trusted more).
    """

    pairs: tuple[tuple[int, int], ...]
    beta: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.beta) and self.beta > 0):
            raise ValueError(f"beta must be a positive finite number, got {self.beta}")
        raw = np.asarray([(int(lo), int(hi)) for lo, hi in self.pairs], dtype=np.int64)
        raw = raw.reshape(-1, 2)
        if raw.size and raw.min() < 0:
            raise ValueError(f"fragment indices must be >= 0, got {int(raw.min())}")
        selfish = raw[raw[:, 0] == raw[:, 1], 0]
        if selfish.size:
            raise ValueError(f"fragment {int(selfish[0])} is related to itself")
        # A single pair (every preference) is already closed.
        closed = _transitive_closure(raw) if len(raw) > 1 else raw
        object.__setattr__(self, "pairs", tuple(sorted(map(tuple, closed.tolist()))))
        object.__setattr__(self, "beta", float(self.beta))

    @property
    def support(self) -> tuple[int, ...]:
        """Sorted indices of the fragments this order relates."""
        return tuple(sorted({i for pair in self.pairs for i in pair}))

    def below_mask(self) -> np.ndarray:
        """``[s, s]`` boolean over `support`: ``mask[i, k]`` is True when ``k < i``."""
        support = self.support
        position = {index: p for p, index in enumerate(support)}
        mask = np.zeros((len(support), len(support)), dtype=bool)
        for low, high in self.pairs:
            mask[position[high], position[low]] = True
        return mask


def preference_orders(pairs: Sequence[tuple[int, int]], *, beta: float = 1.0) -> list[PartialOrder]:
    """One order ``{worse < better}`` per preference, given as ``(worse, better)`` indices."""
    return [PartialOrder(pairs=((worse, better),), beta=beta) for worse, better in pairs]


def _ranked_pairs(indices: Sequence[int], ranking: Ranking | None) -> list[tuple[int, int]]:
    if ranking is None:
        return []
    ranking.check_indices(len(indices))
    return [(indices[low], indices[high]) for low, high in ranking.pairs()]


def demonstration_orders(
    *,
    positive: Sequence[int],
    negative: Sequence[int],
    agent: Sequence[int],
    positive_ranking: Ranking | None = None,
    negative_ranking: Ranking | None = None,
    beta: float = 1.0,
    split: bool = False,
    recent_agent: Sequence[int] = (),
) -> list[PartialOrder]:
    """The demonstration order(s) of Section 3.2 over fragment indices.

    Args:
        positive, negative, agent: fragment indices of each kind of trajectory.
        positive_ranking, negative_ranking: tiers over positions in ``positive`` / ``negative``.
        beta: rationality of the demonstrations.
        split: the CliffWalking variant: two orders, positive > agent (with the positive
            ranking) and positive > negative (with the negative ranking), because there an
            agent trajectory can be as bad as a negative demonstration.
        recent_agent: agent fragments the positives are not ordered above (they stay above
            the negatives): the remedy for demonstrations the agent may outgrow
            (`RewardTrainingConfig.agent_below_positives_until`).

    Returns:
        One order (every negative < every agent < every positive, plus the rankings,
        transitively closed), or two when ``split``; orders that relate nothing are dropped.
    """
    pos_ranked = _ranked_pairs(positive, positive_ranking)
    neg_ranked = _ranked_pairs(negative, negative_ranking)
    if split:
        over_agent = [(a, p) for a in agent for p in positive] + pos_ranked
        over_negative = [(n, p) for n in negative for p in positive] + neg_ranked
        groups = [over_agent, over_negative]
    else:
        tiers_below = [(n, a) for n in negative for a in [*agent, *recent_agent]]
        tiers_below += [(a, p) for a in agent for p in positive]
        # Without agent trajectories the chain negative < agent < positive would break.
        tiers_below += [(n, p) for n in negative for p in positive]
        groups = [tiers_below + pos_ranked + neg_ranked]
    return [PartialOrder(pairs=tuple(pairs), beta=beta) for pairs in groups if pairs]


@dataclass(frozen=True)
class OrderGroup:
    """Orders of equal support size ``s``, stacked.

    Attributes:
        index: ``[m, s]`` int64 fragment index of each support slot.
        below: ``[m, s, s]`` bool, ``below[j, i, k]``: slot k is below slot i in order j.
        beta: ``[m]`` float64 rationality of each order.
    """

    index: torch.Tensor
    below: torch.Tensor
    beta: torch.Tensor


def stack_orders(orders: Sequence[PartialOrder], n_fragments: int) -> list[OrderGroup]:
    """Group orders by support size into dense masks; indices must be < ``n_fragments``."""
    by_size: dict[int, list[PartialOrder]] = {}
    for order in orders:
        support = order.support
        if support and support[-1] >= n_fragments:
            raise ValueError(
                f"order relates fragment {support[-1]}, but there are only {n_fragments} returns"
            )
        if support:
            by_size.setdefault(len(support), []).append(order)
    groups = []
    for same in by_size.values():
        groups.append(
            OrderGroup(
                index=torch.as_tensor(np.array([o.support for o in same]), dtype=torch.int64),
                below=torch.as_tensor(np.stack([o.below_mask() for o in same])),
                beta=torch.tensor([o.beta for o in same], dtype=torch.float64),
            )
        )
    return groups


@dataclass(frozen=True)
class SlotOrders:
    """Orders over ``k`` slots, closed once, as dense masks, for batches of copies of the slots.

    A batch item is a copy of one slot: related to the items of other slots as its slot is,
    and unrelated to the other copies of its own slot (the masks' diagonal is False). This is
    how one slot stands for every agent trajectory in the demonstration order, where they all
    relate to the demonstrations alike and never to each other.

    Attributes:
        below: ``[m, k, k]`` bool, ``below[j, i, l]``: slot l is below slot i in order j.
        beta: ``[m]`` float64 rationality of each order.
    """

    below: torch.Tensor
    beta: torch.Tensor

    def __post_init__(self) -> None:
        shape = list(self.below.shape)
        if self.below.dtype != torch.bool or len(shape) != 3 or shape[1] != shape[2]:
            raise ValueError(f"below must be a bool [m, k, k] mask, got {self.below.dtype} {shape}")
        if list(self.beta.shape) != shape[:1]:
            raise ValueError(f"beta must be [m] = [{shape[0]}], got {list(self.beta.shape)}")

    @classmethod
    def from_orders(cls, orders: Sequence[PartialOrder], n_slots: int) -> SlotOrders:
        """Dense masks ``[m, n_slots, n_slots]`` of (already closed) orders over slot indices."""
        below = torch.zeros((len(orders), n_slots, n_slots), dtype=torch.bool)
        for j, order in enumerate(orders):
            if order.support and order.support[-1] >= n_slots:
                raise ValueError(
                    f"order relates slot {order.support[-1]}, but there are only {n_slots} slots"
                )
            pairs = torch.tensor(order.pairs, dtype=torch.int64).reshape(-1, 2)
            below[j, pairs[:, 1], pairs[:, 0]] = True
        beta = torch.tensor([o.beta for o in orders], dtype=torch.float64)
        return cls(below=below, beta=beta)

    def counts(self) -> torch.Tensor:
        """``[k]`` int64: in how many orders each slot has something below it."""
        return self.below.any(dim=-1).sum(dim=0)

    def restrict(self, slots: torch.Tensor, *, first: int = 0) -> OrderGroup:
        """The orders among batch items ``first .. first + b - 1``, copies of ``slots [b]``."""
        index = torch.arange(first, first + len(slots)).expand(len(self.beta), -1)
        below = self.below.index_select(1, slots).index_select(2, slots)
        return OrderGroup(index=index, below=below, beta=self.beta)


_ABOVE_NEXT = torch.tensor([[[False, True], [False, False]]])


def adjacent_pair_orders(first: int, count: int, *, beta: float = 1.0) -> OrderGroup:
    """``count`` one-pair orders ``{first + 2q + 1 < first + 2q}`` (item 2q above item 2q + 1),
    stacked: `stack_orders` of those `preference_orders`, without building them one by one."""
    index = torch.arange(first, first + 2 * count).reshape(count, 2)
    below = _ABOVE_NEXT.expand(count, -1, -1)
    betas = torch.full((count,), float(beta), dtype=torch.float64)
    return OrderGroup(index=index, below=below, beta=betas)


def _check_returns(returns: torch.Tensor) -> None:
    if returns.ndim != 1:
        raise ValueError(f"returns must be a vector [n], got shape {list(returns.shape)}")
    if not bool(torch.isfinite(returns).all()):
        raise ValueError("returns contain NaN or infinite values")


def rrpo_fragment_terms(
    returns: torch.Tensor, orders: Sequence[PartialOrder] | Sequence[OrderGroup]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-fragment RRPO terms, summed over orders.

    Args:
        returns: ``[n]`` fragment returns ``R(tau_i)``; differentiable.
        orders: partial orders over ``0..n-1``, or their `stack_orders` groups.

    Returns:
        ``terms [n]``: the NLL contributions of each fragment, and ``counts [n]`` (int64): in
        how many orders each fragment has something below it (the normalisation of App. B.1.1).
    """
    _check_returns(returns)
    terms, counts = rrpo_member_terms(returns[None], orders)
    return terms[0], counts


def rrpo_member_terms(
    returns: torch.Tensor, orders: Sequence[PartialOrder] | Sequence[OrderGroup]
) -> tuple[torch.Tensor, torch.Tensor]:
    """`rrpo_fragment_terms` of K ensemble members at once: ``returns [K, n]`` give
    ``terms [K, n]``; ``counts [n]`` depend on the orders only."""
    if returns.ndim != 2:
        raise ValueError(f"member returns must be [K, n], got shape {list(returns.shape)}")
    if not bool(torch.isfinite(returns).all()):
        raise ValueError("returns contain NaN or infinite values")
    n = returns.shape[1]
    groups = _as_groups(orders, n)
    # Multiplying keeps the graph, so a loss with no relations still has a (zero) gradient.
    terms = returns * 0.0
    device = returns.device  # the orders are built on the CPU; the returns may be elsewhere
    counts = torch.zeros(n, dtype=torch.int64, device=device)
    for group in groups:
        size = group.index.shape[1]
        index, below = group.index.to(device), group.below.to(device)
        beta = group.beta.to(device, returns.dtype)[:, None]
        scaled = returns[:, index] * beta  # [K, m, s]
        choice_set = below | torch.eye(size, dtype=torch.bool, device=device)  # itself, below
        scores = scaled[:, :, None, :].expand(-1, -1, size, -1).masked_fill(~choice_set, -math.inf)
        has_below = below.any(dim=-1)  # [m, s]
        term = torch.where(has_below, torch.logsumexp(scores, dim=-1) - scaled, 0.0)
        terms = terms.index_add(1, index.flatten(), term.flatten(1))
        counts.index_add_(0, index.flatten(), has_below.flatten().to(torch.int64))
    return terms, counts


def _as_groups(
    orders: Sequence[PartialOrder] | Sequence[OrderGroup], n_fragments: int
) -> list[OrderGroup]:
    if all(isinstance(o, OrderGroup) for o in orders):
        return list(orders)  # type: ignore[arg-type]
    if all(isinstance(o, PartialOrder) for o in orders):
        return stack_orders(orders, n_fragments)  # type: ignore[arg-type]
    raise TypeError("orders must all be PartialOrder or all OrderGroup")


def rrpo_nll(
    returns: torch.Tensor, orders: Sequence[PartialOrder] | Sequence[OrderGroup]
) -> torch.Tensor:
    """``-log P_RRPO`` (equation main): the scalar sum of `rrpo_fragment_terms`."""
    terms, _ = rrpo_fragment_terms(returns, orders)
    return terms.sum()
