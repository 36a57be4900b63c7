"""True progress for the labelling view: counts the server holds, and what the trainer is doing.

"Answered" is this labeller's answers on the server (it survives a reload), "waiting" is the
server's queue of pairs this labeller could lease now (not the UI's look-ahead), and the trainer's
line is its run's phase, message and the answers it still needs before its next iteration.
The text is built by plain functions, so it is tested without a browser.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from server.client import LeopardClient
from server.schemas import QueueStats, RunPublic, TaskQueue

FINISHED_PHASES = ("finished", "stopped")
RECENT_ANSWERS = 5  # enough to see the pair on screen answered in another tab
ANY_TASK = "every task"


def task_label(task: TaskQueue) -> str:
    """How a (env, run) reads in the task chooser."""
    return task.env + (f" · run {task.run}" if task.run else "")


@dataclass(frozen=True)
class Progress:
    """What the server says, at one moment.

    Attributes:
        answered: this labeller's answers on the server (not retracted), over every env.
        waiting: open pairs this labeller could lease now, over every env and run.
        run: the run whose pairs are on screen (else the latest one updated), if any.
        tasks: every (env, run) with open queries.
        recent: query ids of this labeller's latest answers (another tab's included).
    """

    answered: int
    waiting: int
    run: RunPublic | None = None
    tasks: tuple[TaskQueue, ...] = ()
    recent: frozenset[int] = frozenset()

    @property
    def finished(self) -> bool:
        return self.run is not None and self.run.phase in FINISHED_PHASES


def fetch_progress(api: LeopardClient, *, env: str | None, run: str | None) -> Progress:
    """Ask the server for the counts and the run of ``env`` / ``run`` (None: the latest)."""
    me = api.whoami()
    queue = api.queue_stats()
    recent = frozenset(record.query_id for record in api.list_answers(limit=RECENT_ANSWERS))
    return Progress(
        answered=me.answers,
        waiting=waiting(queue),
        run=pick_run(api.list_runs(), env, run),
        tasks=tuple(queue.tasks),
        recent=recent,
    )


def waiting(queue: QueueStats) -> int:
    return sum(task.available for task in queue.tasks)


def pick_run(runs: Sequence[RunPublic], env: str | None, run: str | None) -> RunPublic | None:
    """The named run; else the latest updated run of ``env``; else the latest updated run."""
    named = [r for r in runs if run is not None and r.name == run]
    if named:
        return named[0]
    of_env = [r for r in runs if env is not None and r.env == env] or list(runs)
    return max(of_env, key=lambda r: r.updated_at, default=None)


def counter_text(answered: int, waiting: int) -> str:
    return f"Answered: **{answered}** · Waiting: **{waiting}**"


def trainer_text(run: RunPublic | None) -> str:
    """One line on the trainer: what it does now, what it needs, or that it has finished."""
    if run is None:
        return "*No trainer has reported a run yet.*"
    where = f"Run **{run.name}** (`{run.env}`), iteration **{run.iteration}**"
    if run.phase in FINISHED_PHASES:
        return f"{where}: **the run has {run.phase}**; it will send no more pairs."
    line = f"{where}: the trainer is *{run.phase.replace('_', ' ')}*"
    if run.message:  # how far, e.g. "1200/256000 steps" or "3/8 answers"
        line += f" ({run.message})"
    if run.answers_needed is not None:
        if run.answers_needed > 0:
            line += f" · it needs **{run.answers_needed}** more answers before its next iteration"
        else:
            line += " · it has the answers it needs for its next iteration"
    return line


def in_task(task: tuple[str, str | None] | None, env: str, run: str | None) -> bool:
    """Whether a pair of (env, run) belongs to the chosen ``task``: (env, run), (env, None)
    for every run of the env, or None for everything."""
    return task is None or task == (env, run) or task == (env, None)


def waiting_in(progress: Progress, task: tuple[str, str | None] | None) -> int:
    """Pairs this labeller could lease now in the chosen (env, run), or anywhere (None)."""
    return sum(t.available for t in progress.tasks if in_task(task, t.env, t.run))


def nothing_to_label_text(
    progress: Progress | None, task: tuple[str, str | None] | None = None
) -> str:
    """What to say when there is no pair to show (``progress`` None: not asked yet) in the
    chosen ``task`` (None: any)."""
    if progress is None:  # the page's first moment: do not guess whether a trainer runs
        return "**Nothing to label yet.** Asking the server what the trainer is doing…"
    if progress.finished:
        assert progress.run is not None
        return (
            f"**Nothing to label: run {progress.run.name} has {progress.run.phase}.** "
            "Thank you! No more pairs will come from it."
        )
    waiting = waiting_in(progress, task)
    if waiting > 0:  # pairs wait on the server; this page has not drawn one yet
        pairs = "pair waits" if waiting == 1 else "pairs wait"
        return (
            f"**Getting a pair ready…** {waiting} {pairs} for you on the server; "
            "the next one appears here as soon as its clips are drawn."
        )
    if progress.run is None:
        return (
            "**Nothing to label yet: waiting for a trainer to start.** Its first pairs appear "
            "here by themselves once it has rolled out its first agent trajectories."
        )
    return (
        "**Nothing to label right now.** The trainer is working on its next pairs; they appear "
        "here by themselves as soon as it sends them."
    )
