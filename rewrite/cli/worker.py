"""``rewrite worker [--data-dir DIR] [--processes N]``: job workers for the HTTP service, on any
host that shares the data dir, the queue (``REWRITE_QUEUE_URL``) and the job store
(``REWRITE_DATABASE_URL``) with the API."""

from __future__ import annotations

import argparse
import signal
import threading

from rewrite.cli.common import CliContext
from rewrite.cli.serve import add_data_dir, service_settings
from rewrite.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``rewrite worker`` to the subcommands."""
    parser = sub.add_parser(
        "worker", help="a job worker for the HTTP service, on any host",
        description="Run jobs of the HTTP service. On another host than `rewrite serve`, point "
                    "REWRITE_QUEUE_URL at the shared Redis, REWRITE_DATABASE_URL at the shared PostgreSQL and "
                    "--data-dir at the shared volume. SIGTERM hands a running job back to the queue.")
    add_data_dir(parser)
    parser.add_argument("--processes", type=int, default=1, metavar="N",
                        help="worker processes, each running one job at a time (default 1)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace, ctx: CliContext) -> int:
    """Run worker processes until SIGINT/SIGTERM (a running job goes back to the queue)."""
    if args.processes < 1:
        raise UserError(f"--processes {args.processes}: give 1 or more")
    service_settings(args)
    if args.processes == 1:
        from app.worker import main

        main()
        return 0
    from app.supervisor import Supervisor

    supervisor = Supervisor(args.processes)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    supervisor.start()
    try:
        stop.wait()
    finally:
        supervisor.stop()
    return 0
