"""The training view: what the trainer is doing, and how the reward model and agent are doing.

The trainer publishes its run as a metrics history (one flat record per entry). This view plots
every numeric series whose name says "loss" (reward-model loss) and every one that says "return"
(ground-truth return), one point per iteration, and shows answers per labeller as bars.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import viser
import viser.uplot

from server.schemas import LabellerStatsPublic, RunPublic
from webui.labelling import set_value
from webui.session import Session

POLL_SECONDS = 2.0
PLOTS = (
    ("loss", "Reward-model loss per iteration"),
    ("return", "Ground-truth return per iteration"),
)
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e")
DISAGREEMENT_TITLE = "Ensemble disagreement over the candidate queries, per iteration"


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


def disagreement_per_iteration(
    records: Sequence[Mapping[str, Any]],
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The reward ensemble's mean disagreement over each iteration's candidate queries (the
    trainer's ``query_disagreement``; none for a single model), as `series_per_iteration`."""
    x, series = series_per_iteration(records, "query_disagreement")
    return x, {name: values for name, values in series.items() if name == "query_disagreement"}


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
        self.gui_status.content = (
            f"Run **{run.name}** on `{run.env}` · phase **{run.phase.replace('_', ' ')}** · "
            f"iteration **{run.iteration}** · {round(100 * run.progress)}% of this phase"
        )
        set_value(self.gui_progress, 100.0 * run.progress)
        for word, title in PLOTS:
            x, series = series_per_iteration(run.metrics, word)
            self._plot(word, title, x, series)
        self._plot("disagreement", DISAGREEMENT_TITLE, *disagreement_per_iteration(run.metrics))

    def _plot(self, word: str, title: str, x: np.ndarray, series: dict[str, np.ndarray]) -> None:
        names = tuple(series)
        known = self._plots.get(word)
        if not names:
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
                    viser.uplot.Series(label="iteration"),
                    *(
                        viser.uplot.Series(
                            label=name,
                            stroke=COLOURS[i % len(COLOURS)],
                            width=2,
                            points={"show": True, "size": 8},  # one iteration is a point
                        )
                        for i, name in enumerate(names)
                    ),
                ),
                title=title,
                scales={"x": viser.uplot.Scale(time=False, auto=True)},
                aspect=3.0,
            )
        self._plots[word] = (names, handle)
