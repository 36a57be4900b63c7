"""The "Label pairs of" chooser: shown when pairs of several (env, run) wait on the server.

The choice goes to the `PairFeed`, whose next leases are of that task only; "every task" leaves
the server's order (priority, then oldest). A task that drains stays listed while chosen.
"""

from __future__ import annotations

from collections.abc import Callable

import viser

from webui.pair_feed import PairFeed
from webui.progress import ANY_TASK, Progress, task_label

Task = tuple[str, str | None]  # (env, run)


class TaskChooser:
    """A dropdown of the waiting tasks, for one browser.

    Args:
        client: the browser.
        feed: its pair feed, told the choice.
        on_chosen: called after a person chose (e.g. to say that the next pairs follow it).
    """

    def __init__(
        self, client: viser.ClientHandle, feed: PairFeed, *, on_chosen: Callable[[], None]
    ) -> None:
        self.feed = feed
        self.on_chosen = on_chosen
        self._task_of: dict[str, Task] = {}
        self.gui_choose = client.gui.add_dropdown(
            "Label pairs of", options=[ANY_TASK], visible=False
        )
        self.gui_choose.on_update(self._on_choose)

    def _on_choose(self, _event: object) -> None:
        self.feed.task = self._task_of.get(self.gui_choose.value)
        self.on_chosen()

    def update(self, progress: Progress) -> None:
        """Offer the tasks the server has open pairs of (hidden while there is only one)."""
        task_of = {task_label(t): (t.env, t.run) for t in progress.tasks}
        chosen = self.gui_choose.value
        if chosen != ANY_TASK and chosen not in task_of:  # keep the choice while it drains
            task_of[chosen] = self._task_of[chosen]
        if task_of != self._task_of:
            self._task_of = task_of
            self.gui_choose.options = [ANY_TASK, *task_of]
        self.gui_choose.visible = len(task_of) > 1 or chosen != ANY_TASK
