"""The service's subcommands of ``rewrite``, registered through the ``rewrite.commands`` entry
point group (pyproject.toml), so that the library's command line never imports the service.

``rewrite serve [--host H] [--port P] [--data-dir DIR] [--workers N] [--open]``: the HTTP job
service (uvicorn) plus N embedded worker processes. With no other configuration everything is
local (SQLite job store and SqliteHuey queue in the data dir); the ``REWRITE_*`` environment
variables of docs/service-operations.md ("Configuration") change that.

``rewrite worker [--data-dir DIR] [--processes N]``: job workers for the HTTP service, on any
host that shares the data dir, the queue (``REWRITE_QUEUE_URL``) and the job store
(``REWRITE_DATABASE_URL``) with the API.
"""

from __future__ import annotations

import argparse
import gc
import ipaddress
import os
import signal
import socket
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from rewrite.cli.common import CliContext, number_in
from rewrite.errors import UserError
from rewrite.outputs import writable_dir

if TYPE_CHECKING:
    from app.settings import Settings


def register_serve(sub: argparse._SubParsersAction) -> None:
    """Add ``rewrite serve`` to the subcommands (entry point ``rewrite.commands:serve``)."""
    parser = sub.add_parser(
        "serve", help="the HTTP job service with embedded workers",
        description="The HTTP job service (OpenAPI docs at /docs) with N embedded worker processes. By default "
                    "the queue and the job store live in the data dir (no external service); set "
                    "REWRITE_QUEUE_URL=redis://... and REWRITE_DATABASE_URL=postgresql://... to share them "
                    "with `rewrite worker` processes on other hosts. All REWRITE_* settings: "
                    "docs/service-operations.md.")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=port_number, default=8000, help="port (default 8000)")
    add_data_dir(parser)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, metavar="N",
                        help="worker processes to run beside the API (default: one per core; 0 for an API-only "
                             "process whose jobs run on `rewrite worker` elsewhere)")
    parser.add_argument("--open", action="store_true",
                        help="no authentication, for local use only (refused unless --host is a loopback address)")
    parser.add_argument("--keys-file", type=Path, metavar="FILE",
                        help="API keys, one per line (same as REWRITE_API_KEYS_FILE)")
    parser.set_defaults(func=serve)


port_number = number_in(1, 65535, "port", kind=int)
"""argparse type of ``--port``: a TCP port."""


def add_data_dir(parser: argparse.ArgumentParser) -> None:
    """``--data-dir``, shared by ``serve`` and ``worker``."""
    parser.add_argument("--data-dir", type=Path, metavar="DIR",
                        help="uploads, subjects and results, shared by all workers (REWRITE_DATA_DIR; "
                             "default ~/.local/share/video-rewrite)")


def service_settings(args: argparse.Namespace) -> Settings:
    """The service settings once ``--data-dir`` is applied, with a writable data dir.

    The flag becomes ``REWRITE_DATA_DIR``, so that worker processes and the app read the same
    settings as this process.
    """
    from app.settings import Settings

    if args.data_dir is not None:
        os.environ["REWRITE_DATA_DIR"] = str(writable_dir(args.data_dir, what="--data-dir").resolve())
    settings = Settings()
    writable_dir(settings.data_dir, what="data dir (REWRITE_DATA_DIR)")
    return settings


def _loopback(host: str) -> bool:
    """Whether ``host`` resolves to a loopback address (``--open`` may listen only there)."""
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def serve(args: argparse.Namespace, ctx: CliContext) -> int:
    """Serve the API (uvicorn) with the embedded workers until SIGINT/SIGTERM."""
    import uvicorn

    from app.api import create_app
    from app.supervisor import Supervisor

    if args.workers < 0:
        raise UserError(f"--workers {args.workers}: give 0 or more worker processes")
    if args.open:
        os.environ["REWRITE_OPEN"] = "1"
    if args.keys_file is not None:
        os.environ["REWRITE_API_KEYS_FILE"] = str(args.keys_file.resolve())
    settings = service_settings(args)
    if settings.open and not _loopback(args.host):
        raise UserError(f"--open serves without authentication, so it only listens on a loopback address, not "
                        f"{args.host}; drop --host or configure API keys (REWRITE_API_KEYS)")
    app = create_app(settings)
    # The ~140,000 objects of the libraries and the app live as long as the process. Left to the
    # collector, every full collection walks them all (140 ms of CPU; 100-320 ms pauses of every
    # request measured on a loaded machine); frozen, it walks only what requests made since.
    gc.freeze()
    listening = _listen(args.host, args.port)  # before the workers start: a busy port is a one-line error
    # Subject builds inside a worker use a process pool; share the cores among the workers.
    os.environ.setdefault("REWRITE_WORKERS", str(max(1, (os.cpu_count() or 1) // max(1, args.workers))))
    supervisor = Supervisor(args.workers)
    supervisor.start()
    if not args.quiet:  # a server's banner and access log belong in its log file too, not only on a terminal
        store = "postgresql" if settings.store_url.startswith("postgresql") else "sqlite"
        queue = "redis" if settings.queue_url else "sqlite"
        print(f"rewrite serve: http://{args.host}:{args.port} (API docs /docs), {args.workers} worker(s), "
              f"data {settings.data_dir}, store {store}, queue {queue}"
              + (", OPEN: no authentication" if settings.open else ""), file=sys.stderr)
    # uvicorn re-raises the SIGINT/SIGTERM it stopped on once it is done; with these handlers
    # that ends in the `finally` below (stopping the workers) instead of killing this process.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _exit_quietly)
    config = uvicorn.Config(app, log_level="warning" if args.quiet else "info", timeout_graceful_shutdown=5)
    try:
        uvicorn.Server(config).run(sockets=[listening])
    except SystemExit:
        pass
    finally:
        supervisor.stop()
    # As for workers (app.worker.main): all state is stored; skip seconds of library finalisation.
    sys.stderr.flush()
    os._exit(0)


def _listen(host: str, port: int) -> socket.socket:
    """A socket bound to ``host:port`` for uvicorn, or a one-line error saying why it cannot be."""
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        server = socket.create_server((host, port), family=family, backlog=2048)
    except OSError as error:
        raise UserError(f"cannot listen on {host}:{port} ({error.strerror or error}); is another server using the "
                        "port? choose another with --port, or check --host") from None
    # asyncio turns Nagle's algorithm off (TCP_NODELAY) only on connections whose socket says IPPROTO_TCP;
    # create_server's says 0. With Nagle on, uvicorn's second write of a response (the body after the
    # headers) waited for the client's delayed ACK: ~40 ms on every call of a keep-alive connection.
    return socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP, fileno=server.detach())


def _exit_quietly(signum: int, _frame: object) -> None:
    """SIGINT/SIGTERM handler: unwind to ``serve``'s ``finally`` (stop the workers), no traceback."""
    raise SystemExit(0)


def register_worker(sub: argparse._SubParsersAction) -> None:
    """Add ``rewrite worker`` to the subcommands (entry point ``rewrite.commands:worker``)."""
    parser = sub.add_parser(
        "worker", help="a job worker for the HTTP service, on any host",
        description="Run jobs of the HTTP service. On another host than `rewrite serve`, point "
                    "REWRITE_QUEUE_URL at the shared Redis, REWRITE_DATABASE_URL at the shared PostgreSQL and "
                    "--data-dir at the shared volume. SIGTERM hands a running job back to the queue.")
    add_data_dir(parser)
    parser.add_argument("--processes", type=int, default=1, metavar="N",
                        help="worker processes, each running one job at a time (default 1)")
    parser.set_defaults(func=work)


def work(args: argparse.Namespace, ctx: CliContext) -> int:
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
