"""The training view: what the trainer is doing, and how the reward model and agent are doing.

The trainer publishes its run as a metrics history (one flat record per entry: one per
iteration, and a thinned reward-model loss curve with ``reward_step``). Each plot is one
`PlotSpec` in `PLOTS`: a title, axis labels with units, and a function from the history to an
x array and named y series. To add a plot, add a spec (nothing else changes). Answers per
labeller show as bars.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.uplot

from server.schemas import LabellerStatsPublic, RunPublic
from webui.labelling import set_value
from webui.session import Session

POLL_SECONDS = 2.0
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2")
Records = Sequence[Mapping[str, Any]]
Series = tuple[np.ndarray, dict[str, np.ndarray]]
WHOLE_STEPS = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10_000)
Y_AXIS_PIXELS = 80  # room for values like "-1,000" and "0.0001" beside the y axis


def series_per_iteration(
    records: Sequence[Mapping[str, Any]], word: str
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Numeric series named with ``word``, one value per iteration (the last record wins).

    Args:
        records: the run's metrics history.
        word: e.g. ``"loss"``; matched inside metric names.

    Returns:
        Iterations ``[K]`` ascending, and per series name values ``[K]`` (NaN where missing).
    """
    values: dict[str, dict[int, float]] = {}
    for index, record in enumerate(records):
        iteration = int(record.get("iteration", index))
        for name, value in record.items():
            if word in name and isinstance(value, int | float) and not isinstance(value, bool):
                values.setdefault(name, {})[iteration] = float(value)
    iterations = sorted({it for per_name in values.values() for it in per_name})
    x = np.asarray(iterations, dtype=np.float64)
    series = {
        name: np.asarray([per_name.get(it, np.nan) for it in iterations], dtype=np.float64)
        for name, per_name in sorted(values.items())
    }
    return x, series


def named_per_iteration(records: Records, names: Mapping[str, str]) -> Series:
    """The metrics ``names`` (metric -> legend label) per iteration, relabelled; NaN gaps."""
    x, series = series_per_iteration(records, "")
    return x, {label: series[name] for name, label in names.items() if name in series}


def loss_per_step(records: Records) -> Series:
    """The reward-model loss against its training step counted over all iterations.

    Each iteration is its own series (so the iteration shows by colour); steps of an iteration
    start after the earlier iterations' ``reward_steps``. Without per-step records, the loss
    per iteration.
    """
    steps = [r for r in records if "reward_step" in r and _number(r.get("reward_loss"))]
    if not steps:
        return series_per_iteration(records, "loss")
    per_iteration = {int(r["iteration"]): r for r in records if "reward_steps" in r}
    offsets, total = {}, 0
    for iteration in sorted({int(r["iteration"]) for r in steps} | set(per_iteration)):
        offsets[iteration] = total
        total += int(per_iteration.get(iteration, {}).get("reward_steps", 0) or 0)
    points = sorted(
        (
            offsets[int(r["iteration"])] + int(r["reward_step"]),
            int(r["iteration"]),
            r["reward_loss"],
        )
        for r in steps
    )
    x = np.asarray([step for step, _, _ in points], dtype=np.float64)
    series = {}
    for iteration in sorted({it for _, it, _ in points}):
        values = [loss if it == iteration else np.nan for _, it, loss in points]
        series[f"iteration {iteration}"] = np.asarray(values, dtype=np.float64)
    return x, series


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class PlotSpec:
    """One plot of the training tab.

    Attributes:
        key: a stable name for the plot.
        title: shown above it.
        x_label: the x axis, with its unit.
        y_label: the y axis, with its unit.
        series: the run's metrics history -> (x ``[K]``, {legend label: y ``[K]``}).
        integer_x: x counts iterations (ticks on whole numbers only).
        integer_y: y counts things (ticks on whole numbers only).
    """

    key: str
    title: str
    x_label: str
    y_label: str
    series: Callable[[Records], Series]
    integer_x: bool = True
    integer_y: bool = False


FEEDBACK_SERIES = {
    "feedback_preferences": "preferences (strict)",
    "feedback_equal": "equal",
    "feedback_positive": "positive demos",
    "feedback_negative": "negative demos",
}
RETURN_SERIES = {"true_return_mean": "mean per episode", "true_return": "true return"}
# The trainer's ``query_disagreement``: an ensemble's mean disagreement over the candidates.
DISAGREEMENT_SERIES = {"query_disagreement": "variance of P(a better) across members"}
PLOTS: tuple[PlotSpec, ...] = (
    PlotSpec(
        "feedback",
        "Feedback the trainer had, per iteration",
        "iteration",
        "count (so far)",
        lambda records: named_per_iteration(records, FEEDBACK_SERIES),
        integer_y=True,
    ),
    PlotSpec(
        "return",
        "True return of the agent, per iteration",
        "iteration",
        "env return / episode",
        lambda records: named_per_iteration(records, RETURN_SERIES),
    ),
    PlotSpec(
        "loss",
        "Reward-model loss per training step",
        "reward-model training step (all iterations)",
        "LEOPARD loss",
        loss_per_step,
        integer_x=False,
    ),
    PlotSpec(  # shown only for a reward-model ensemble (a single model records none)
        "disagreement",
        "Ensemble disagreement over the candidate queries, per iteration",
        "iteration",
        "mean variance",
        lambda records: named_per_iteration(records, DISAGREEMENT_SERIES),
    ),
)


def labeller_bars(stats: LabellerStatsPublic, *, width: int = 30) -> str:
    """Answers per labeller as a markdown bar chart (one line each, longest bar = most answers)."""
    if not stats.labellers:
        return "*No answers yet.*"
    most = max(max(item.answers for item in stats.labellers), 1)
    lines = []
    for item in sorted(stats.labellers, key=lambda s: -s.answers):
        bar = "█" * max(round(width * item.answers / most), 1 if item.answers else 0)
        median = f", median {item.median_seconds:.1f} s" if item.median_seconds is not None else ""
        lines.append(f"`{item.labeller}` {bar} **{item.answers}**{median}")
    return "  \n".join(lines)


class TrainingView:
    """The widgets of the training tab for one browser, refreshed by a polling thread.

    Args:
        client: the browser.
        session: its signed-in session.
    """

    def __init__(self, client: viser.ClientHandle, session: Session) -> None:
        self.client = client
        self.session = session
        self._stop = threading.Event()
        self._plots: dict[str, tuple[tuple[str, ...], viser.GuiUplotHandle]] = {}
        self.plots = PLOTS
        gui = client.gui
        self.gui_run = gui.add_dropdown("Run", options=["(no runs yet)"])
        self.gui_status = gui.add_markdown("*Waiting for the trainer to report a run…*")
        self.gui_progress = gui.add_progress_bar(0.0, animated=False)
        self.gui_plot_slot = gui.add_folder("Plots", expand_by_default=True)
        self.gui_labellers_title = gui.add_markdown("**Answers per labeller**")
        self.gui_labellers = gui.add_markdown("")
        self.gui_run.on_update(self._on_run)

    def _on_run(self, _event: object) -> None:
        self.refresh()

    def start(self) -> None:
        threading.Thread(target=self._run, name="leopard-training", daemon=True).start()

    def stop(self) -> None:
        self._stop.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.refresh()
            self._stop.wait(POLL_SECONDS)

    def refresh(self) -> None:
        """Fetch the runs and the selected run's env statistics, and redraw."""
        api = self.session.api
        if api is None:
            return
        try:
            runs = {run.name: run for run in api.list_runs()}
            run = runs.get(self.gui_run.value)
            if runs and run is None:
                self.gui_run.options = sorted(runs)  # selects the first, which refreshes again
                return
            stats = api.labeller_stats(run.env) if run is not None else None
        except Exception as error:
            self.session.report(error)
            return
        self.session.clear_error()
        if run is None:
            return
        with self.client.atomic():
            self._show_run(run)
            if stats is not None:
                self.gui_labellers.content = labeller_bars(stats)

    def _show_run(self, run: RunPublic) -> None:
        status = (
            f"Run **{run.name}** on `{run.env}` · phase **{run.phase.replace('_', ' ')}** · "
            f"iteration **{run.iteration}** · {round(100 * run.progress)}% of this phase"
        )
        if run.message:
            status += f"  \n*{run.message}*"
        if run.answers_needed:
            status += (
                f"  \nIt needs **{run.answers_needed}** more answers before its next iteration."
            )
        self.gui_status.content = status
        set_value(self.gui_progress, 100.0 * run.progress)
        for spec in self.plots:
            x, series = spec.series(run.metrics)
            self._plot(spec, x, series)

    def _plot(self, spec: PlotSpec, x: np.ndarray, series: dict[str, np.ndarray]) -> None:
        names = tuple(series)
        known = self._plots.get(spec.key)
        if not names or len(x) == 0:
            return
        data = (x, *series.values())
        if known is not None and known[0] == names:
            known[1].data = data
            return
        if known is not None:
            known[1].remove()
        with self.gui_plot_slot:
            handle = self.client.gui.add_uplot(
                data,
                (
                    viser.uplot.Series(label=spec.x_label),
                    *(
                        viser.uplot.Series(
                            label=name,
                            stroke=COLOURS[i % len(COLOURS)],
                            width=2,
                            # one iteration is a point; a loss curve is a line
                            points={"show": spec.integer_x, "size": 8},
                        )
                        for i, name in enumerate(names)
                    ),
                ),
                title=spec.title,
                scales={"x": viser.uplot.Scale(time=False, auto=True)},
                axes=_axes(spec),
                aspect=4.0,
                padding=(16, 24, 0, 0),  # room above the top tick's value
            )
        self._plots[spec.key] = (names, handle)


def _axes(spec: PlotSpec) -> tuple[viser.uplot.Axis, viser.uplot.Axis]:
    x_axis = viser.uplot.Axis(label=spec.x_label, labelSize=20)
    y_axis = viser.uplot.Axis(label=spec.y_label, size=Y_AXIS_PIXELS, labelSize=20)
    if spec.integer_x:
        x_axis["incrs"] = WHOLE_STEPS
    if spec.integer_y:
        y_axis["incrs"] = WHOLE_STEPS
    return x_axis, y_axis
