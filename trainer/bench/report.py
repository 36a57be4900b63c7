"""Tables from per-job JSON files: results.csv and table.md in the paper's layouts, then
each seed's final return.

Every number is recomputed from the job files (``trainer.bench.runner.load_results``), so the
table of a sweep spread over several sittings is always the table of everything finished.
Final ground-truth return is the return of the last iteration; mean ± standard error over
seeds (standard deviation with ``ddof=1`` over ``sqrt(n)``). For CliffWalking the paper's
outlier rule applies (Table 4): a run below -3000 on any iteration from the second on is left
out of the means and counted in the outlier table instead.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trainer.bench.methods import ACTIVE_STRATEGIES, ACTIVE_VARIANTS, EPOCH_SETTINGS, METHODS

OUTLIER_ENVS = frozenset({"leopard/CliffWalking-v0"})
OUTLIER_THRESHOLD = -3000.0

# (section title, methods in row order); Table 2 of the paper, plus the preferences-only pair.
BASELINE_SECTIONS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "Preferences and positive demonstrations",
        (
            "leopard-prefs-pos",
            "leopard-prefs-pos-early",
            "ailp",
            "ailp-ensemble",
            *(f"ailp-e{e}" for e in EPOCH_SETTINGS),
            *(f"deepirl-rlhf-e{e}" for e in EPOCH_SETTINGS),
        ),
    ),
    (
        "Positive demonstrations only",
        (
            "leopard-pos",
            "leopard-pos-early",
            "ailp-pos",
            *(f"ailp-pos-e{e}" for e in EPOCH_SETTINGS),
            *(f"deepirl-e{e}" for e in EPOCH_SETTINGS),
        ),
    ),
    ("Preferences only", ("leopard-prefs", "rlhf")),
)
# Not in the paper: the same agent and budget on the env's true reward, no feedback.
REFERENCE_METHOD = "true-reward"
# Table 3: LEOPARD with each feedback mix.
MIX_METHODS: tuple[str, ...] = (
    "leopard-prefs",
    "leopard-pos",
    "leopard-prefs-pos",
    "leopard-pos-neg",
    "leopard-all",
)
# Not in the paper (issue 22): query selection with an ensemble (and its exploration variants),
# beside the single model.
ACTIVE_QUERY_METHODS: tuple[str, ...] = tuple(
    f"leopard-{stem}{suffix}"
    for stem in ("prefs", "prefs-pos")
    for suffix in (
        "",
        *(f"-{s}{e}" for s in ACTIVE_STRATEGIES for e in ACTIVE_VARIANTS),
    )
)
# The methods that make the active-query section: without one of them it is not shown (the
# plain single-model rows alone are Table 3's).
ACTIVE_STRATEGY_METHODS = tuple(m for m in ACTIVE_QUERY_METHODS if m not in MIX_METHODS)


def is_outlier(env_id: str, returns: Sequence[float]) -> bool:
    """The paper's CliffWalking rule: below -3000 on any iteration from the second on.

    ``returns[0]`` is the first iteration (the random-policy rollouts of Algorithm 1).
    """
    return env_id in OUTLIER_ENVS and any(r < OUTLIER_THRESHOLD for r in returns[1:])


def standard_error(values: Sequence[float]) -> float:
    """Sample standard deviation over sqrt(n); 0 for a single value."""
    if len(values) < 2:
        return 0.0
    return float(np.std(values, ddof=1) / math.sqrt(len(values)))


@dataclass(frozen=True)
class Summary:
    """One (env, method) over its seeds, outliers already left out.

    Attributes:
        curve_mean: ``[iterations + 1]`` mean return per iteration over the kept seeds.
        curve_stderr: ``[iterations + 1]`` its standard error.
    """

    env_id: str
    method: str
    finals: tuple[float, ...]
    outliers: int
    curve_mean: tuple[float, ...]
    curve_stderr: tuple[float, ...]

    @property
    def seeds(self) -> int:
        """Runs finished, outliers included."""
        return len(self.finals) + self.outliers

    @property
    def mean(self) -> float:
        return float(np.mean(self.finals)) if self.finals else math.nan

    @property
    def stderr(self) -> float:
        return standard_error(self.finals)


def summarise(results: Iterable[Mapping[str, Any]]) -> dict[tuple[str, str], Summary]:
    """Group job results by (env, method) and reduce them to `Summary`s."""
    grouped: dict[tuple[str, str], list[list[float]]] = {}
    for result in results:
        returns = [float(r) for r in result["returns"]]
        if not returns:
            raise ValueError(f"job {result['method']} seed {result['seed']} has no returns")
        grouped.setdefault((result["env_id"], result["method"]), []).append(returns)
    summaries = {}
    for (env_id, method), runs in sorted(grouped.items()):
        kept = [run for run in runs if not is_outlier(env_id, run)]
        length = min((len(run) for run in kept), default=0)
        columns = [[run[i] for run in kept] for i in range(length)]
        summaries[env_id, method] = Summary(
            env_id,
            method,
            finals=tuple(run[-1] for run in kept),
            outliers=len(runs) - len(kept),
            curve_mean=tuple(float(np.mean(c)) for c in columns),
            curve_stderr=tuple(standard_error(c) for c in columns),
        )
    return summaries


def write_csv(results: Iterable[Mapping[str, Any]], path: Path) -> None:
    """One row per (env, method, seed, iteration) with its ground-truth return."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "env_id",
                "method",
                "seed",
                "iteration",
                "ground_truth_return",
                "outlier",
                "wall_time_s",
            ]
        )
        for r in sorted(results, key=lambda r: (r["env_id"], r["method"], r["seed"])):
            outlier = is_outlier(r["env_id"], r["returns"])
            for iteration, value in enumerate(r["returns"]):
                writer.writerow(
                    [
                        r["env_id"],
                        r["method"],
                        r["seed"],
                        iteration,
                        value,
                        int(outlier),
                        round(float(r.get("wall_time_s", 0.0)), 2),
                    ]
                )


def sig3(value: float) -> str:
    """Three significant figures without exponents, as the paper prints (5650, -46.8, 1.34)."""
    if not math.isfinite(value):
        return "–"
    if value == 0:
        return "0"
    decimals = 2 - math.floor(math.log10(abs(value)))
    rounded = round(value, decimals)
    return f"{rounded:.{max(decimals, 0)}f}"


def _cell(summary: Summary | None, best: bool) -> str:
    if summary is None or not summary.finals:
        return "–"
    mean = f"**{sig3(summary.mean)}**" if best else sig3(summary.mean)
    return f"{mean} ± {sig3(summary.stderr)} (n={len(summary.finals)})"


def _section_table(
    rows: Sequence[str],
    envs: Sequence[str],
    summaries: Mapping[tuple[str, str], Summary],
    *,
    with_epochs: bool,
) -> list[str]:
    present = [m for m in rows if any((e, m) in summaries for e in envs)]
    if not present:
        return []
    best: dict[str, str | None] = dict.fromkeys(envs)
    for env in envs if len(present) > 1 else ():  # a lone row is not "best" of anything
        scored = [
            (summaries[env, m].mean, m)
            for m in present
            if (env, m) in summaries and summaries[env, m].finals
        ]
        best[env] = max(scored)[1] if scored else None
    head = ["Method", "RM epochs per iter"] if with_epochs else ["Feedback types"]
    lines = [
        "| " + " | ".join(head + [_env_title(e) for e in envs]) + " |",
        "|" + "---|" * (len(head) + len(envs)),
    ]
    for name in present:
        method = METHODS[name]
        plain_leopard = method.loss == "leopard" and not method.reward_training
        label = "LEOPARD (ours)" if plain_leopard and with_epochs else method.label
        first = [label, method.epochs_label] if with_epochs else [method.label]
        cells = [_cell(summaries.get((e, name)), best[e] == name) for e in envs]
        lines.append("| " + " | ".join(first + cells) + " |")
    return lines


def _env_title(env_id: str) -> str:
    return env_id.split("/")[-1]


def _outlier_table(envs: Sequence[str], summaries: Mapping[tuple[str, str], Summary]) -> list[str]:
    lines = []
    for env in (e for e in envs if e in OUTLIER_ENVS):
        order = list(METHODS)
        rows = sorted(
            (s for (e, _), s in summaries.items() if e == env), key=lambda s: order.index(s.method)
        )
        lines += [
            f"Outliers for {_env_title(env)} (below {OUTLIER_THRESHOLD:.0f} on any "
            "iteration from the second on), left out of the tables above:",
            "",
            "| Method | RM epochs per iteration | Outliers (%) |",
            "|---|---|---|",
        ]
        for s in rows:
            method = METHODS[s.method]
            pct = 100.0 * s.outliers / s.seeds
            lines.append(
                f"| {method.label} (`{s.method}`) | {method.epochs_label} | "
                f"{s.outliers} of {s.seeds} ({pct:.0f}%) |"
            )
        lines.append("")
    return lines


def table_markdown(summaries: Mapping[tuple[str, str], Summary]) -> str:
    """table.md: Table 2 (baselines), Table 3 (feedback mixes), Table 4 (outliers), and the
    true-reward reference when it ran."""
    envs = sorted({env for env, _ in summaries})
    out = ["# Final ground-truth return (mean ± standard error over seeds, n kept seeds)", ""]
    reference = _section_table((REFERENCE_METHOD,), envs, summaries, with_epochs=True)
    if reference:
        out += [
            "## Reference: RL on the true reward (same agent and budget, no feedback)",
            "",
            *reference,
            "",
        ]
    baselines = []
    for title, rows in BASELINE_SECTIONS:
        lines = _section_table(rows, envs, summaries, with_epochs=True)
        if lines:
            baselines += [f"### {title}", "", *lines, ""]
    if baselines:
        out += ["## LEOPARD against baselines (paper Table 2)", "", *baselines]
    mix = _section_table(MIX_METHODS, envs, summaries, with_epochs=False)
    if mix:
        out += ["## LEOPARD with each feedback mix (paper Table 3)", "", *mix, ""]
    active = _section_table(ACTIVE_QUERY_METHODS, envs, summaries, with_epochs=False)
    if active and any((e, m) in summaries for e in envs for m in ACTIVE_STRATEGY_METHODS):
        out += ["## Active query selection with a reward-model ensemble (ours)", "", *active, ""]
    outliers = _outlier_table(envs, summaries)
    if outliers:
        out += ["## Outliers (paper Table 4)", "", *outliers]
    return "\n".join(out).rstrip() + "\n"


def per_seed_markdown(results: Iterable[Mapping[str, Any]]) -> str:
    """Each run's final return by seed (outliers in brackets), method rows in registry order.

    Means hide bimodal outcomes (on CliffWalking a run either finds the goal or stays near
    -250); this section shows them.
    """
    by_run: dict[tuple[str, str], dict[int, Mapping[str, Any]]] = {}
    for result in results:
        by_run.setdefault((result["env_id"], result["method"]), {})[int(result["seed"])] = result
    order = {name: index for index, name in enumerate(METHODS)}
    out = ["## Final return of each seed", "", "`seed: return`; outliers in brackets.", ""]
    for env in sorted({env for env, _ in by_run}):
        out += [f"### {_env_title(env)}", "", "| Method | Final return by seed |", "|---|---|"]
        methods = sorted((m for e, m in by_run if e == env), key=lambda m: order.get(m, len(order)))
        for method in methods:
            runs = by_run[env, method]
            cells = []
            for seed in sorted(runs):
                value = sig3(float(runs[seed]["returns"][-1]))
                outlier = is_outlier(env, runs[seed]["returns"])
                cells.append(f"{seed}: [{value}]" if outlier else f"{seed}: {value}")
            out.append(f"| `{method}` | {', '.join(cells)} |")
        out.append("")
    return "\n".join(out).rstrip() + "\n"


def write_report(results: Sequence[Mapping[str, Any]], out_dir: Path) -> dict[str, Path]:
    """Write results.csv and table.md into ``out_dir``; returns their paths."""
    if not results:
        raise ValueError(f"no finished jobs under {out_dir}; nothing to report")
    summaries = summarise(results)
    paths = {"csv": out_dir / "results.csv", "table": out_dir / "table.md"}
    write_csv(results, paths["csv"])
    paths["table"].write_text(table_markdown(summaries) + "\n" + per_seed_markdown(results))
    return paths
