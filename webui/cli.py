"""``leopard ui``: serve the labelling web UI for a feedback server."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import warnings
from pathlib import Path

EXIT_BAD_INPUT = 2  # `leopard up` restarts no child that exits with it


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "ui",
        help="serve the web UI: label clips, upload and rank demonstrations, watch training",
        description="Serve the web UI (viser) for a LEOPARD feedback server.",
    )
    parser.add_argument(
        "--server", required=True, help="feedback server URL, e.g. http://127.0.0.1:8000"
    )
    parser.add_argument("--host", default="127.0.0.1", help="interface to listen on")
    parser.add_argument("--port", type=int, default=8080, help="port to listen on")
    parser.add_argument(
        "--token",
        default=os.environ.get("LEOPARD_TOKEN"),
        help="labeller token for browsers on this machine that have none remembered; others "
        "sign in with their own (default: $LEOPARD_TOKEN)",
    )
    parser.add_argument(
        "--cache-dir", type=Path, default=None, help="where rendered clips are kept"
    )
    parser.add_argument(
        "--clip-height", type=int, default=240, help="pixel height of one clip (width follows)"
    )
    parser.add_argument("--ahead", type=int, default=3, help="pairs rendered ahead per browser")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    # Imported here so that `leopard --help` does not load viser (it imports trainer.envs,
    # which sets MuJoCo and pygame to draw off-screen).
    from webui.app import UIConfig, build_server

    # A browser that closes mid-frame leaves its threads one update to send; viser drops it and
    # warns, which is expected here, not a fault.
    warnings.filterwarnings("ignore", message="Queued a GuiUpdateMessage on a closed connection")
    options = {"cache_dir": args.cache_dir} if args.cache_dir is not None else {}
    if args.cache_dir is not None:
        try:
            args.cache_dir.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            print(
                f"leopard ui: error: --cache-dir {args.cache_dir} cannot be used as a "
                f"directory ({error.strerror})",
                file=sys.stderr,
            )
            return EXIT_BAD_INPUT
    try:
        config = UIConfig(
            server_url=args.server,
            host=args.host,
            port=args.port,
            token=args.token,
            clip_height=args.clip_height,
            ahead=args.ahead,
            **options,
        )
    except ValueError as error:  # names the setting: server_url, port, clip_height or ahead
        print(f"leopard ui: error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    server = build_server(config)
    print(
        f"leopard ui: http://{config.host}:{server.get_port()} (server {config.server_url})",
        flush=True,
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with contextlib.suppress(KeyboardInterrupt):
        stop.wait()
    server.stop()
    return 0
