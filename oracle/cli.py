"""``leopard oracle``: answer the server's queries from ground truth, as a synthetic person.

Handlers import their dependencies (numpy, the HTTP client) only when they run, so that
``leopard --help`` stays instant.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from types import FrameType
from urllib.parse import urlsplit


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``leopard oracle`` to the ``leopard`` command line."""
    oracle = subparsers.add_parser(
        "oracle",
        help="answer the server's queries from ground truth, as a synthetic person",
        description=(
            "Lease queries, answer them with a scripted teacher from the fragments' "
            "ground-truth returns, and (with --demos) upload demonstrations and their "
            "rankings, through the same HTTP calls as the web UI. Stops on Ctrl-C or after "
            "--max-answers answers."
        ),
    )
    oracle.add_argument("--server", required=True, help="server URL, e.g. http://127.0.0.1:8000")
    oracle.add_argument("--token", required=True, help="a labeller token")
    oracle.add_argument("--env", default=None, help="answer only this env's queries")
    oracle.add_argument("--max-answers", type=int, default=None, help="stop after N answers")
    oracle.add_argument("--demos", default=None, help="upload the demonstrations under DIR")
    oracle.add_argument("--seed", type=int, default=None, help="seeds the teacher's draws")
    teacher = oracle.add_argument_group("teacher (defaults: the paper's oracle)")
    teacher.add_argument("--beta", type=float, default=1.0, help="rationality (inf: always right)")
    teacher.add_argument("--mistake-prob", type=float, default=0.0)
    teacher.add_argument("--equal-threshold", type=float, default=0.0)
    teacher.add_argument(
        "--equal-ties",
        action="store_true",
        help="answer 'equal' when both fragments are worth exactly the same (the paper: a coin)",
    )
    teacher.add_argument("--skip-threshold", type=float, default=None)
    oracle.set_defaults(handler=_run_oracle)


def _stop_on_sigterm(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt  # `docker stop` ends the oracle like Ctrl-C


def _stop_between_requests(stop: threading.Event) -> None:
    """From now on Ctrl-C and SIGTERM set ``stop`` instead of raising: an HTTP request cut off
    halfway by KeyboardInterrupt could leave the client's connection pool locked at exit."""

    def request_stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)


def _run_oracle(args: argparse.Namespace) -> int:
    import numpy as np

    from oracle.person import Oracle, OracleConfig
    from oracle.teacher import Teacher
    from server.client import LeopardAPIError, LeopardClient, ServerUnavailable
    from trainer.demos import RANKING_FILE, find_demo_sets

    url = urlsplit(args.server)
    if url.scheme not in ("http", "https") or not url.hostname:
        print(
            f"leopard oracle: error: --server {args.server!r} is not an http(s) URL with a "
            "host, e.g. http://127.0.0.1:8000",
            file=sys.stderr,
        )
        return 2
    if args.demos is not None and not find_demo_sets(args.demos):
        print(
            f"leopard oracle: error: --demos {args.demos} holds no demonstrations made by "
            f"`leopard demos make` (no */{RANKING_FILE} under it)",
            file=sys.stderr,
        )
        return 2

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # one line per request drowns the log
    log = logging.getLogger("leopard.oracle")
    teacher = Teacher(
        beta=args.beta,
        mistake_prob=args.mistake_prob,
        equal_threshold=args.equal_threshold,
        equal_ties=args.equal_ties,
        skip_threshold=args.skip_threshold,
    )
    signal.signal(signal.SIGTERM, _stop_on_sigterm)
    stop = threading.Event()

    def idle(seconds: float) -> None:
        stop.wait(seconds)  # ends at once on Ctrl-C

    with LeopardClient(args.server, args.token) as client:
        oracle = Oracle(
            client,
            sleep=idle,
            rng=np.random.default_rng(args.seed),
            config=OracleConfig(env=args.env, teacher=teacher),
        )
        try:
            while args.demos is not None:  # uploads are idempotent: retry until it is up
                try:
                    oracle.upload_demonstrations(args.demos)
                    break
                except ServerUnavailable as error:
                    log.warning("server unavailable (%s); retrying the demonstrations", error)
                    idle(oracle.config.idle_seconds)
            _stop_between_requests(stop)
            log.info(
                "answering %s queries on %s (Ctrl-C stops)", args.env or "every env's", args.server
            )
            given = oracle.run(max_answers=args.max_answers, stop=stop)
            outcome = "stopped" if stop.is_set() else "done"
            log.info("%s: %d answers %s", outcome, given, dict(oracle.answers))
        except KeyboardInterrupt:
            log.info("stopped: %d answers %s", sum(oracle.answers.values()), dict(oracle.answers))
        except LeopardAPIError as error:  # a wrong token or env: retrying would not help
            log.error("the server refused: %s", error)
            return 2
    return 0
