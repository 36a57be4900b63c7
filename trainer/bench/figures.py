"""Figures like the paper's: ground-truth return per iteration, mean with shaded standard error.

Solid lines are smoothed means (centred moving average), dashed lines the raw means, as in
the paper's Figures 2-3 and their appendix breakdowns. One PNG per (env, figure group); a group
whose methods have no results is not drawn. When the sweep has the true-reward reference, every
figure shows it as a grey dotted line.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a display
import matplotlib.pyplot as plt
import numpy as np

from trainer.bench.methods import EPOCH_SETTINGS, METHODS, Method
from trainer.bench.report import (
    ACTIVE_QUERY_METHODS,
    ACTIVE_STRATEGY_METHODS,
    MIX_METHODS,
    REFERENCE_METHOD,
    Summary,
)

EARLY_METHODS = ("leopard-prefs-pos-early", "leopard-pos-early")
# Groups drawn only when one of these methods ran (their other members come from every sweep).
REQUIRED: Mapping[str, Sequence[str]] = {
    "active_queries": ACTIVE_STRATEGY_METHODS,
    "outgrown_demos": EARLY_METHODS,
}

SMOOTHING = 1  # half-width, in iterations, of the centred moving average

# Figure groups: (file stem, title, candidate methods, pick the best of each label only).
GROUPS: tuple[tuple[str, str, tuple[str, ...], bool], ...] = (
    (
        "baselines_prefs_pos",
        "Preferences and positive demos vs baselines",
        (
            "leopard-prefs-pos",
            "ailp",
            *(f"ailp-e{e}" for e in EPOCH_SETTINGS),
            *(f"deepirl-rlhf-e{e}" for e in EPOCH_SETTINGS),
        ),
        True,
    ),
    (
        "baselines_pos",
        "Positive demos only vs baselines",
        (
            "leopard-pos",
            "ailp-pos",
            *(f"ailp-pos-e{e}" for e in EPOCH_SETTINGS),
            *(f"deepirl-e{e}" for e in EPOCH_SETTINGS),
        ),
        True,
    ),
    ("mix", "LEOPARD with each feedback mix", MIX_METHODS, False),
    ("active_queries", "Query selection with a reward-model ensemble", ACTIVE_QUERY_METHODS, False),
    (
        "outgrown_demos",
        "Demos the agent outscores: the paper's order vs demos above early agents",
        (*EARLY_METHODS, *(name.removesuffix("-early") for name in EARLY_METHODS)),
        False,
    ),
    ("prefs", "Preferences only: LEOPARD vs RLHF", ("leopard-prefs", "rlhf"), False),
    (
        "deepirl_rlhf_epochs",
        "DeepIRL then RLHF by RM epochs per iteration",
        tuple(f"deepirl-rlhf-e{e}" for e in EPOCH_SETTINGS),
        False,
    ),
    (
        "deepirl_epochs",
        "DeepIRL by RM epochs per iteration",
        tuple(f"deepirl-e{e}" for e in EPOCH_SETTINGS),
        False,
    ),
    (
        "ailp_epochs",
        "AILP (prefs + pos demos) by RM epochs per iteration",
        ("ailp", *(f"ailp-e{e}" for e in EPOCH_SETTINGS)),
        False,
    ),
)


def smooth(values: Sequence[float] | np.ndarray, *, half_width: int = SMOOTHING) -> np.ndarray:
    """Centred moving average over ``2 * half_width + 1`` iterations (fewer at the ends).

    Centred rather than trailing, so the smoothed curve does not lag the raw one.
    """
    raw = np.asarray(values, dtype=float)
    return np.array(
        [raw[max(0, t - half_width) : t + half_width + 1].mean() for t in range(len(raw))]
    )


def best_per_label(names: Sequence[str], summaries: Mapping[str, Summary]) -> list[str]:
    """Keep, for each table label (e.g. "AILP"), only its setting with the best final mean."""
    best: dict[str, str] = {}
    for name in names:
        if name not in summaries or not summaries[name].finals:
            continue
        label = METHODS[name].label
        if label not in best or summaries[name].mean > summaries[best[label]].mean:
            best[label] = name
    return list(best.values())


def _mix_label(method: Method) -> str:
    """The label of the plain LEOPARD method with the same feedback mix (its Table 3 row; the
    registry lists the plain methods first)."""
    plain = next(m for m in METHODS.values() if m.loss == "leopard" and m.mix == method.mix)
    return plain.label.lower()


def _legend(name: str, pick_best: bool) -> str:
    method = METHODS[name]
    if method.loss == "leopard" and method.label.startswith("LEOPARD"):
        # A variant named after LEOPARD itself: say which feedback it ran on too.
        return method.label if pick_best else f"{method.label}: {_mix_label(method)}"
    if method.loss == "leopard":
        return f"LEOPARD ({method.label.lower()})" if not pick_best else "LEOPARD"
    if method.epochs is None:
        epochs = "dynamic"
    else:
        epochs = f"{method.epochs} epoch{'s' if method.epochs > 1 else ''}"
    return f"{method.label} ({epochs})"


def plot_group(
    names: Sequence[str],
    summaries: Mapping[str, Summary],
    path: Path,
    *,
    title: str,
    pick_best: bool = False,
    reference: Summary | None = None,
) -> list[str]:
    """Draw one figure of several methods' per-iteration curves and save it as a PNG.

    ``reference`` (RL on the true reward) is drawn raw, as a grey dotted line without a band.

    Returns:
        The legend's labels, in order.
    """
    fig, ax = plt.subplots(figsize=(6.0, 4.0), dpi=110, layout="constrained")
    if reference is not None:
        ax.plot(
            np.arange(len(reference.curve_mean)),
            reference.curve_mean,
            color="grey",
            linestyle=":",
            zorder=3,  # above the methods' lines, which it may run along
            label=METHODS[REFERENCE_METHOD].label,
        )
    for index, name in enumerate(names):
        summary = summaries[name]
        mean = np.asarray(summary.curve_mean)
        stderr = np.asarray(summary.curve_stderr)
        iterations = np.arange(len(mean))
        color = f"C{index}"
        ax.fill_between(iterations, mean - stderr, mean + stderr, color=color, alpha=0.2)
        ax.plot(iterations, smooth(mean), color=color, label=_legend(name, pick_best))
        ax.plot(iterations, mean, color=color, linestyle="--", linewidth=0.8)
    ax.set_xlabel("iteration")
    ax.set_ylabel("ground-truth return")
    ax.set_title(title, fontsize=10)
    # Below the axes, never over the curves; the saved box grows to hold long labels whole.
    fig.legend(fontsize=8, loc="outside lower center")
    ax.grid(alpha=0.3)
    fig.savefig(path, bbox_inches="tight")
    labels = [text.get_text() for text in fig.legends[0].get_texts()]
    plt.close(fig)
    return labels


def write_figures(summaries: Mapping[tuple[str, str], Summary], out_dir: Path) -> list[Path]:
    """Every figure group with results, per env, as ``<env>_<group>.png`` in ``out_dir``."""
    written = []
    for env_id in sorted({env for env, _ in summaries}):
        by_method = {m: s for (e, m), s in summaries.items() if e == env_id and s.finals}
        env_name = env_id.split("/")[-1]
        for stem, title, candidates, pick_best in GROUPS:
            present = [m for m in candidates if m in by_method]
            names = best_per_label(present, by_method) if pick_best else present
            if not names or (stem in REQUIRED and not set(names) & set(REQUIRED[stem])):
                continue
            path = out_dir / f"{env_name}_{stem}.png"
            plot_group(
                names,
                by_method,
                path,
                title=f"{env_name}: {title}",
                pick_best=pick_best,
                reference=by_method.get(REFERENCE_METHOD),
            )
            written.append(path)
    return written
