"""The trainer daemon: `trainer.loop.LeopardLoop` fed by the server, checkpointed, resumable.

The loop does the work of Algorithm 1; the daemon only supplies its `FeedbackSource`
(`ServerFeedbackSource`), reacts to the loop's phase callbacks, and brings a loop back to where
its latest checkpoint left it. After the random rollouts and after each iteration it
checkpoints, then uploads the new rollouts; while the loop asks for preferences the source
creates the queries on the server and waits for people.

Stopping: the first SIGTERM or Ctrl-C asks for a stop at the next safe point (at once while
waiting for feedback or for the server; otherwise at the end of the iteration, after its
checkpoint); a second one exits immediately, leaving the latest checkpoint to resume from.
"""

from __future__ import annotations

import json
import logging
import sys
import threading
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from server.client import LeopardAPIError
from trainer.daemon.checkpoint import Checkpoint, CheckpointStore
from trainer.daemon.config import DaemonConfig
from trainer.daemon.preflight import StartupError
from trainer.daemon.retry import StopRequested
from trainer.daemon.server_source import ServerFeedback, ServerFeedbackSource
from trainer.daemon.startup import EXIT_BAD_START, Prepared
from trainer.daemon.state import DaemonState
from trainer.daemon.status import RunStatus, StatusReporter
from trainer.envs import env_defaults
from trainer.loop import LeopardLoop, Phase

logger = logging.getLogger("leopard.trainer")

EXIT_OK, EXIT_FAILED, EXIT_INTERRUPTED = 0, 1, 130
LOSS_POINTS = 50  # reward-loss history points per iteration sent to the runs API


class AgentProgress(BaseCallback):
    """Reports progress through an agent-training phase of known length."""

    def __init__(self, status: StatusReporter, steps: int) -> None:
        super().__init__()
        self.status = status
        self.steps = steps
        self._start = 0

    def _on_training_start(self) -> None:
        self._start = self.model.num_timesteps

    def _on_step(self) -> bool:
        done = self.model.num_timesteps - self._start
        self.status.progress(done / self.steps, message=f"{done}/{self.steps} steps")
        return True


class TrainerDaemon:
    """One run of LEOPARD against the server.

    Args:
        config: budgets, wait policy, model settings.
        env: the env id (also its name on the server).
        run: the run's name.
        run_dir: its directory (checkpoints, TensorBoard, orderings).
        server: the server connection.
        status: where the status goes.
        stop: set to stop at the next safe point.
    """

    def __init__(
        self,
        *,
        config: DaemonConfig,
        env: str,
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
        self.stop = stop
        self.store = CheckpointStore(run_dir / "checkpoints")
        self.pool_ids: list[int] = []
        self.new_ids: list[int] = []
        latest = self.store.latest()
        if latest is not None:
            self._check_resumable(latest)
        state = DaemonState() if latest is None else DaemonState.load(latest.path)
        self.source = ServerFeedbackSource(
            server,
            ledger=state.ledger,
            delivered=state.delivered,
            trajectory_ids=lambda: self.pool_ids + self.new_ids,
            iteration=lambda: self.loop.iteration,
            wait=config.wait,
            status=status,
        )
        loop_config = config.loop_config(env)
        self.loop = LeopardLoop(
            loop_config,
            self.source,
            rng=np.random.default_rng(config.seed),
            callback=self._on_phase,
            agent_callback=AgentProgress(status, loop_config.steps_per_phase),
        )
        self._check_budget()
        if latest is not None:
            self._restore(latest, state)

    # -- running -----------------------------------------------------------------------------

    def run_loop(self) -> None:
        """Run (or finish) the run's iterations; StopRequested ends it early."""
        if self.store.latest() is None:
            self.status.phase("rolling_out", iteration=0)
            self.loop.start()
        while self.loop.iteration < self.config.iterations:
            self.loop.iterate()
        self.status.phase("finished", iteration=self.loop.iteration)
        logger.info("run %s finished %d iterations", self.run, self.loop.iteration)

    def _on_phase(self, phase: Phase, loop: LeopardLoop) -> None:
        if phase == "preferences":
            # The pool now holds the rollouts uploaded last round.
            self.pool_ids, self.new_ids = self.pool_ids + self.new_ids, []
            self.status.phase("training_reward", iteration=loop.iteration)
        elif phase == "reward_model":
            self._write_orderings(loop.iteration)
            self.status.phase("training_agent", iteration=loop.iteration)
        else:  # "random_rollouts" or "agent": an iteration is complete
            if phase == "agent":
                self._record_iteration(loop)
            self._checkpoint()
            self.status.phase("uploading", iteration=loop.iteration)
            self._upload_new()
            self._stop_if_asked(f"after iteration {loop.iteration}")

    def _stop_if_asked(self, where: str) -> None:
        if self.stop.is_set():
            raise StopRequested(f"stopped {where}")

    def _upload_new(self) -> None:
        latest = self.store.latest()
        self.new_ids = self.server.upload_trajectories(
            self.loop.new_trajectories,
            iteration=self.loop.iteration,
            checkpoint=None if latest is None else latest.path.name,
        )

    # -- what is recorded --------------------------------------------------------------------

    def _record_iteration(self, loop: LeopardLoop) -> None:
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
        }
        record |= {f"feedback_{name}": count for name, count in report.feedback_counts.items()}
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
            iteration=loop.iteration,
            rng_state=dict(loop.rng.bit_generator.state),
            pool=list(loop.pool),
            pool_ids=list(self.pool_ids),
            new_trajectories=list(loop.new_trajectories),
            ledger=self.source.ledger,
            delivered=self.source.delivered,
            metrics=[dict(m) for m in self.status.status.metrics],
        )

        previous = self.store.latest()

        def write(directory: Path) -> None:
            state.save(directory, previous=None if previous is None else previous.path)
            loop.agent.save(directory / "agent.zip")
            if isinstance(loop.agent, OffPolicyAlgorithm):
                loop.agent.save_replay_buffer(directory / "replay_buffer.pkl")
            torch.save(loop.reward_model.state_dict(), directory / "reward_model.pt")

        meta = {"run": self.run, "iteration": loop.iteration}
        meta |= _resume_settings(self.env, self.config)
        checkpoint = self.store.save(state.label, meta, write)
        self.status.checkpointed(checkpoint.path.name)
        logger.info("checkpoint %s written", checkpoint.path.name)

    def _check_resumable(self, checkpoint: Checkpoint) -> None:
        settings = _resume_settings(self.env, self.config)
        for name, value in settings.items():
            if checkpoint.meta.get(name) != value:
                raise StartupError(
                    f"run '{self.run}' in {self.run_dir} was started with {name}="
                    f"{checkpoint.meta.get(name)!r}, not {value!r}; resume it with the same "
                    "setting or pick another --run"
                )

    def _check_budget(self) -> None:
        # Random rollouts shorter than one episode per environment would leave no trajectory
        # to draw fragments from; say so now rather than after the first phase.
        n_envs = self.loop.recorder.num_envs
        horizon = env_defaults(self.env).horizon
        steps = self.config.steps_per_iteration
        if steps < n_envs * horizon:
            raise StartupError(
                f"rollout_steps {self.config.rollout_steps} gives {steps} steps per phase "
                f"(over iterations + 1 = {self.config.iterations + 1} phases), fewer than one "
                f"episode of {horizon} steps in each of the {n_envs} environments"
            )

    def _restore(self, checkpoint: Checkpoint, state: DaemonState) -> None:
        loop = self.loop
        loop.iteration = state.iteration
        loop.pool = list(state.pool)
        loop.new_trajectories = list(state.new_trajectories)
        loop.preferences = self.source.delivered_preferences(state.pool_ids)
        loop.rng.bit_generator.state = state.rng_state
        weights = torch.load(checkpoint.path / "reward_model.pt", weights_only=True)
        loop.reward_model.load_state_dict(weights)
        loop.agent = type(loop.agent).load(
            checkpoint.path / "agent.zip", env=loop.venv, device="cpu"
        )
        if isinstance(loop.agent, OffPolicyAlgorithm):
            loop.agent.load_replay_buffer(checkpoint.path / "replay_buffer.pkl")
        self.pool_ids = list(state.pool_ids)
        self.status.restore(tuple(state.metrics))
        self.status.checkpointed(checkpoint.path.name)
        logger.info("resuming run %s from checkpoint %s", self.run, checkpoint.path.name)
        if loop.iteration <= self.config.iterations:
            # The checkpoint precedes the upload: send again (same keys, so no duplicates).
            self._upload_new()


def _resume_settings(env: str, config: DaemonConfig) -> dict[str, Any]:
    """Settings a resumed run must share with its checkpoint: with others, replaying an
    iteration would send different content under the same idempotency keys."""
    return {
        "env": env,
        "queries_per_iteration": config.queries_per_iteration,
        "fragment_length": config.fragment_length,
        "newest_bias": config.newest_bias,
    }


# -- the process -----------------------------------------------------------------------------


def run_daemon(ready: Prepared, stop: threading.Event) -> int:
    """Build the daemon from checked settings and run it; returns the exit code."""
    torch.set_num_threads(1)  # the daemon shares small machines with the server and the UI

    def publish(status: RunStatus) -> None:
        ready.client.put_run(
            ready.run,
            env=ready.env,
            phase=status.phase,
            iteration=status.iteration,
            progress=status.progress,
            metrics=status.metrics,
            checkpoint=status.checkpoint,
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
