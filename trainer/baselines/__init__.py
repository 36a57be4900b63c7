"""Baseline reward-learning losses compared against LEOPARD in the paper (Section 4.2).

Each module is one loss family, written as a pure torch function of reward-model outputs so it
can be unit-tested against its definition and plugged into the same reward model, agent and
budget as LEOPARD (only the loss differs):

- `bradley_terry`: RLHF (Christiano et al. 2017), preferences only.
- `deep_irl`: MaxEnt deep IRL (Wulfmeier et al. 2015), deterministic-dynamics form.
- `ailp`: the demonstration and preference losses of AILP (Taranovic et al. 2023).
- `schedule`: which loss each iteration of "DeepIRL then RLHF" uses.
"""
