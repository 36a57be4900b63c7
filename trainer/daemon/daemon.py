"""The trainer daemon: `trainer.loop.LeopardLoop` fed by the server, checkpointed, resumable.

The loop does the work of Algorithm 1; the daemon only supplies its `FeedbackSource`
(`ServerFeedbackSource`), reacts to the loop's events, and checkpoints the loop's state and
parts beside its own. After the random rollouts and after each iteration it checkpoints, then
uploads the new rollouts; while the loop asks for preferences the source creates the queries
on the server and waits for people.

Stopping: the first SIGTERM or Ctrl-C sets the stop event. A wait for people or for the server
ends at once; reward-model training ends before its next step (the resumed run repeats it from
the last checkpoint); agent training ends at its next env step and is checkpointed where it
stopped, so the resumed run finishes that agent phase. A second signal exits immediately,
leaving the latest checkpoint to resume from.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback

from server.client import LeopardAPIError
from trainer.daemon.checkpoint import Checkpoint, CheckpointStore
from trainer.daemon.config import TrainerConfig
from trainer.daemon.preflight import StartupError
from trainer.daemon.server_source import ServerFeedback, ServerFeedbackSource
from trainer.daemon.startup import EXIT_BAD_START, Prepared
from trainer.daemon.state import DaemonState
from trainer.daemon.status import RunStatus, StatusReporter
from trainer.envs.ref import EnvRef
from trainer.interrupt import StopRequested
from trainer.loop import LeopardLoop, LoopEvent
from trainer.loop_state import LoopState
from trainer.parts import build_loop_parts, load_loop_parts
from trainer.query_selection import SCORED

logger = logging.getLogger("leopard.trainer")

EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 130
LOSS_POINTS = 50  # reward-loss history points per iteration sent to the runs API
# Checkpoints of format 1 (before the loop saved its own state) cannot be resumed.
CHECKPOINT_FORMAT = 2


class AgentProgress(BaseCallback):
    """Reports progress through an agent-training phase of known length.

    Args:
        status: where progress goes.
        steps: the phase's length in env steps.
        target: the agent's step count at which the current phase ends.
    """

    def __init__(self, status: StatusReporter, steps: int, target: Callable[[], int]) -> None:
        super().__init__()
        self.status = status
        self.steps = steps
        self.target = target

    def _on_step(self) -> bool:
        done = self.steps - max(self.target() - self.model.num_timesteps, 0)
        report_steps(self.status, done, self.steps)
        return True


def report_steps(status: StatusReporter, done: int, steps: int) -> None:
    """Progress through a phase of ``steps`` env steps (agent training, random rollouts)."""
    status.progress(done / steps, message=f"{done}/{steps} steps")


class TrainerDaemon:
    """One run of LEOPARD against the server.

    Args:
        config: budgets, wait policy, model settings.
        env: the env it trains in.
        run: the run's name.
        run_dir: its directory (checkpoints, TensorBoard, orderings).
        server: the server connection.
        status: where the status goes.
        stop: set to stop at the next safe point.
    """

    def __init__(
        self,
        *,
        config: TrainerConfig,
        env: EnvRef,
        run: str,
        run_dir: Path,
        server: ServerFeedback,
        status: StatusReporter,
        stop: threading.Event,
    ) -> None:
        self.config = config
        self.env = env
        self.run = run
        self.run_dir = run_dir
        self.server = server
        self.status = status
        self.store = CheckpointStore(run_dir / "checkpoints")
        # Seconds of the current iteration spent waiting for people (for the iteration's line).
        self._phase_started, self._waited_s = time.monotonic(), 0.0
        latest = self.store.latest()
        if latest is not None:
            self._check_resumable(latest)
        state = DaemonState() if latest is None else DaemonState.load(latest.path)
        self.pool_ids: list[int] = list(state.pool_ids)
        self.new_ids: list[int] = []
        self.source = ServerFeedbackSource(
            server,
            ledger=state.ledger,
            delivered=state.delivered,
            trajectory_ids=lambda: self.pool_ids + self.new_ids,
            iteration=lambda: self.loop.iteration,
            wait=config.wait,
            status=status,
            selection=lambda: self.loop.query_selection,
            scorer=(
                (lambda pool, pairs: self.loop.score_pairs(pool, pairs))
                if config.query_selection in SCORED
                else None
            ),
        )
        parts = (
            build_loop_parts(env, config)
            if latest is None
            else load_loop_parts(env, config, latest.path)
        )
        self.loop = LeopardLoop(
            config,
            self.source,
            parts,
            rng=np.random.default_rng(config.seed),
            callback=self._on_event,
            agent_callback=AgentProgress(status, config.steps_per_iteration, self._agent_target),
            rollout_progress=lambda done, steps: report_steps(status, done, steps),
            stop=stop,
        )
        if latest is not None:
            self._restore(latest, state)

    # -- running -----------------------------------------------------------------------------

    def run_loop(self) -> None:
        """Run (or finish) the run's iterations; StopRequested ends it early."""
        if not self.loop.state.started:
            self.status.phase("rolling_out", iteration=0)
        try:
            self.loop.run()
        except StopRequested:
            if self.loop.state.agent_phase is not None:
                self._checkpoint()  # agent training stopped part way: resume it from here
            raise
        self.status.phase("finished", iteration=self.loop.iteration)
        logger.info("run %s finished %d iterations", self.run, self.loop.iteration)

    def _agent_target(self) -> int:
        phase = self.loop.state.agent_phase
        return 0 if phase is None else phase.target_timesteps

    def _on_event(self, event: LoopEvent, loop: LeopardLoop) -> None:
        now = time.monotonic()
        if event == "preferences":
            self._waited_s, self._phase_started = now - self._phase_started, now
            # The pool now holds the rollouts uploaded last round.
            self.pool_ids, self.new_ids = self.pool_ids + self.new_ids, []
            self.status.phase("training_reward", iteration=loop.iteration)
        elif event == "reward_model":
            self._write_orderings(loop.iteration)
            self.status.phase("training_agent", iteration=loop.iteration)
        else:  # "random_rollouts" or "agent": an iteration is complete
            if event == "agent":
                self._record_iteration(loop, trained_s=now - self._phase_started)
            self._checkpoint()
            self.status.phase("uploading", iteration=loop.iteration)
            self._upload_new()
            self._phase_started = time.monotonic()  # waiting for people starts now
            if loop.stop.is_set():
                raise StopRequested(f"stopped after iteration {loop.iteration}")

    def _upload_new(self) -> None:
        latest = self.store.latest()
        self.new_ids = self.server.upload_trajectories(
            self.loop.new_trajectories,
            iteration=self.loop.iteration,
            checkpoint=None if latest is None else latest.path.name,
            progress=lambda done, total: self.status.progress(
                done / total, message=f"{done}/{total} trajectories"
            ),
        )

    # -- what is recorded --------------------------------------------------------------------

    def _record_iteration(self, loop: LeopardLoop, *, trained_s: float) -> None:
        report = loop.reports[-1]
        losses = report.reward_training.losses
        # Steps of earlier iterations, from the history (which survives a resume).
        step = sum(m.get("reward_steps", 0) for m in self.status.status.metrics)
        mean_return = report.agent_return_mean
        record: dict[str, Any] = {
            "iteration": report.iteration,
            "reward_steps": len(losses),
            "reward_loss_first": losses[0] if losses else None,
            "reward_loss_last": losses[-1] if losses else None,
            "reward_stop_reason": report.reward_training.stop_reason,
            "true_return_mean": mean_return if np.isfinite(mean_return) else None,
            "episodes": len(report.agent_returns),
            "waiting_seconds": round(self._waited_s, 3),
            "training_seconds": round(trained_s, 3),
        }
        if report.query_disagreement is not None:
            record["query_disagreement"] = report.query_disagreement
        if self.config.agent_reward_std is not None:
            record["reward_scale"] = report.reward_scale
        record |= {f"feedback_{name}": count for name, count in report.feedback_counts.items()}
        logger.info("%s", _iteration_line(record, self.config.iterations))
        scalars = {k: float(v) for k, v in record.items() if isinstance(v, int | float)}
        self.status.record(record, scalars=scalars, step=report.iteration)
        # A thinned loss curve for the runs API; the full one goes to TensorBoard.
        keep: list[int] = []
        if losses:
            keep = np.unique(np.linspace(0, len(losses) - 1, LOSS_POINTS).astype(int)).tolist()
        for k in keep:
            self.status.record(
                {"iteration": report.iteration, "reward_step": int(k), "reward_loss": losses[k]},
                scalars={"reward/loss": losses[k]},
                step=step + int(k),
            )

    def _write_orderings(self, iteration: int) -> None:
        directory = self.run_dir / "orderings"
        directory.mkdir(exist_ok=True)
        summary = {"iteration": iteration, "cursor": self.source.ledger.cursor}
        summary |= self.source.orderings()
        path = directory / f"iteration-{iteration:04d}.json"
        path.write_text(json.dumps(summary, indent=1))

    # -- checkpoints -------------------------------------------------------------------------

    def _checkpoint(self) -> None:
        loop = self.loop
        state = DaemonState(
            pool_ids=list(self.pool_ids),
            ledger=self.source.ledger,
            delivered=self.source.delivered,
            metrics=[dict(m) for m in self.status.status.metrics],
        )
        previous = self.store.latest()

        def write(directory: Path) -> None:
            loop.state_dict().save(directory, previous=None if previous is None else previous.path)
            loop.parts.save(directory)
            state.save(directory)

        partial = loop.state.agent_phase is not None
        label = f"it{loop.iteration:04d}" + ("-agent-partial" if partial else "")
        meta = {"format": CHECKPOINT_FORMAT, "run": self.run, "iteration": loop.iteration}
        meta["partial"] = partial
        meta |= _resume_settings(self.env, self.config)
        checkpoint = self.store.save(label, meta, write)
        self.status.checkpointed(checkpoint.path.name)
        logger.info("checkpoint %s written", checkpoint.path.name)

    def _check_resumable(self, checkpoint: Checkpoint) -> None:
        if checkpoint.meta.get("format", 1) != CHECKPOINT_FORMAT:
            raise StartupError(
                f"run '{self.run}' in {self.run_dir} was checkpointed by an older leopard "
                f"(format {checkpoint.meta.get('format', 1)}); start it again under another --run"
            )
        settings = _resume_settings(self.env, self.config)
        for name, value in settings.items():
            stored = checkpoint.meta.get(name, _RESUME_DEFAULTS.get(name))
            if stored != value:
                raise StartupError(
                    f"run '{self.run}' in {self.run_dir} was started with {name}="
                    f"{stored!r}, not {value!r}; resume it with the same "
                    "setting or pick another --run"
                )

    def _restore(self, checkpoint: Checkpoint, state: DaemonState) -> None:
        self.loop.load_state_dict(LoopState.load(checkpoint.path))
        if len(self.pool_ids) != len(self.loop.pool):
            raise StartupError(
                f"checkpoint {checkpoint.path} holds {len(self.pool_ids)} server ids for a pool "
                f"of {len(self.loop.pool)} trajectories; it is damaged, pick another --run"
            )
        self.status.restore(tuple(state.metrics))
        self.status.checkpointed(checkpoint.path.name)
        logger.info("resuming run %s from checkpoint %s", self.run, checkpoint.path.name)
        # The checkpoint precedes the upload: send again (same keys, so no duplicates).
        self._upload_new()


def _iteration_line(record: dict[str, Any], iterations: int) -> str:
    """One line per iteration for the log (`leopard up` shows it)."""
    mean = record["true_return_mean"]
    first, last = record["reward_loss_first"], record["reward_loss_last"]
    loss = "no steps" if first is None else f"{first:.3f} -> {last:.3f}"
    return (
        f"iteration {record['iteration']}/{iterations}: true return "
        f"{'unknown' if mean is None else f'{mean:.1f}'}, reward loss {loss} "
        f"({record['reward_steps']} steps, {record['reward_stop_reason']}), answers used "
        f"{record.get('feedback_preferences', 0)} preferences + "
        f"{record.get('feedback_equal', 0)} equal, waited {record['waiting_seconds']:.1f} s, "
        f"trained {record['training_seconds']:.1f} s"
    )


# Resume settings added later: a checkpoint without one was written with its default.
_RESUME_DEFAULTS: dict[str, Any] = {
    "query_selection": "newest",
    "rare_fraction": 0.25,
    "candidate_factor": 8,
    "ensemble_size": 1,
    "prior_scale": 0.0,
}


def _resume_settings(env: EnvRef, config: TrainerConfig) -> dict[str, Any]:
    """Settings a resumed run must share with its checkpoint: with others, replaying an
    iteration would send different content under the same idempotency keys (or, for the
    ensemble size and its priors, load weights of another shape)."""
    return {
        "env": env.to_dict(),
        "queries_per_iteration": config.queries_per_iteration,
        "fragment_length": config.fragment_length,
        "newest_fraction": config.newest_fraction,
        "query_selection": config.query_selection,
        "rare_fraction": config.rare_fraction,
        "candidate_factor": config.candidate_factor,
        "ensemble_size": config.reward_model.ensemble_size,
        "prior_scale": config.reward_model.prior_scale,
    }


# -- the process -----------------------------------------------------------------------------


def run_daemon(ready: Prepared, stop: threading.Event) -> int:
    """Build the daemon from checked settings and run it; returns the exit code."""
    torch.set_num_threads(1)  # the daemon shares small machines with the server and the UI

    def publish(status: RunStatus) -> None:
        ready.client.put_run(
            ready.run,
            env=ready.env_name,
            phase=status.phase,
            iteration=status.iteration,
            progress=status.progress,
            metrics=status.metrics,
            checkpoint=status.checkpoint,
            message=status.message or None,
            answers_needed=status.answers_needed,
        )

    status = StatusReporter(
        publish, tensorboard_dir=ready.run_dir / "tensorboard", show_bar=ready.progress
    )
    try:
        daemon = TrainerDaemon(
            config=ready.config,
            env=ready.env,
            run=ready.run,
            run_dir=ready.run_dir,
            server=ready.server,
            status=status,
            stop=stop,
        )
        daemon.run_loop()
    except StartupError as error:
        print(f"leopard trainer: error: {error}", file=sys.stderr)
        return EXIT_BAD_START
    except StopRequested as reason:
        logger.info("%s", reason)
        status.phase("stopped", iteration=status.status.iteration)
        return EXIT_OK
    except KeyboardInterrupt:
        logger.warning("interrupted; resume from the latest checkpoint")
        return EXIT_INTERRUPTED
    except LeopardAPIError as error:
        logger.error("the server refused a request: %s", error)
        return EXIT_FAILED
    finally:
        status.close()
    return EXIT_OK
