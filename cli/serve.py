"""`vsss worker` (the tournament worker) and `vsss serve` (the web service beside it).

`vsss serve` runs the FastAPI app with uvicorn in this process (the Rerun web viewer's
files served by the app itself, under /viewer/), and the tournament worker as a child process
(`python -m cli worker`), restarted if it dies; it stops the worker when it exits.
"""

from __future__ import annotations

import errno
import logging
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Annotated

import typer

from cli.common import ExecutorKind, check_workers, console, fail, one_line, open_league

RAY_ADDRESS_ENV = "VSSS_RAY_ADDRESS"

WORKER_STOP_WAIT_S = 60.0  # the worker finishes its batches in flight before it exits
WORKER_RESTART_WAIT_S = 5.0
_WILDCARD_HOSTS = ("", "0.0.0.0", "::")


def _log_to_stderr() -> None:
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("alembic").setLevel(logging.WARNING)  # "Context impl SQLiteImpl", ...


# --- vsss worker ------------------------------------------------------------------------------


def _ray_address(ctx: typer.Context, executor: ExecutorKind, address: str | None) -> str | None:
    """The Ray address in effect: `--address` with the local executor is an error; the same
    from the environment is ignored (one variable can serve a whole deployment's commands)."""
    if address is None or executor is ExecutorKind.RAY:
        return address
    source = ctx.get_parameter_source("address")  # by name: typer vendors its own click
    if source is not None and source.name == "ENVIRONMENT":
        logging.getLogger("league.daemon").warning(
            "%s is set but the executor is local: ignored", RAY_ADDRESS_ENV
        )
        return None
    raise fail("--address applies to --executor ray only")


def worker_command(
    ctx: typer.Context,
    workers: Annotated[
        int | None,
        typer.Option(
            help="worker processes (default: cores), or Ray batches in flight (default: "
            "twice the cluster's CPUs)"
        ),
    ] = None,
    executor: Annotated[
        ExecutorKind, typer.Option(help="local worker processes, or Ray tasks")
    ] = ExecutorKind.LOCAL,
    address: Annotated[
        str | None,
        typer.Option(
            envvar=RAY_ADDRESS_ENV,
            help="ray: the cluster, host:port, auto or ray://host:port (default: a local "
            "Ray instance)",
        ),
    ] = None,
    poll: Annotated[float, typer.Option(help="seconds between looks when idle")] = 1.0,
    once: Annotated[
        bool, typer.Option("--once", help="run what is runnable now, then exit")
    ] = False,
    batch_size: Annotated[int, typer.Option(help="matches per lockstep batch")] = 10,
    exit_with_parent: Annotated[bool, typer.Option(hidden=True)] = False,
) -> None:
    """Play stored tournaments (pending, or left running by a runner that died) as they
    come. SIGTERM or Ctrl-C stops it after the batches in flight; a second one at once."""
    from league.daemon import TournamentDaemon
    from league.settings import get_settings

    check_workers(workers)
    if poll <= 0:
        raise typer.BadParameter("poll must be positive", param_hint="--poll")
    if batch_size < 1:
        raise typer.BadParameter("batch size must be at least 1", param_hint="--batch-size")
    address = _ray_address(ctx, executor, address)
    _log_to_stderr()
    db = open_league()
    try:
        worker = TournamentDaemon(
            db,
            data_dir=get_settings().data_dir,
            workers=workers,
            executor_kind=executor.value,
            address=address,
            poll_s=poll,
            batch_size=batch_size,
            exit_with_parent=exit_with_parent,
        )
    except Exception as err:  # Ray missing, its cluster unreachable, ...
        db.dispose()
        raise fail(f"cannot start the {executor.value} executor: {one_line(err)}") from None
    signals = 0

    def on_signal(signum: int, _frame: object) -> None:
        nonlocal signals
        signals += 1
        if signals > 1:
            raise KeyboardInterrupt  # abandon the batches in flight: their claims are released
        logging.getLogger("league.daemon").info(
            "%s: stopping after the batches in flight", signal.Signals(signum).name
        )
        worker.stop()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        worker.run(once=once)
    except KeyboardInterrupt:
        logging.getLogger("league.daemon").info("stopped at once: batches in flight abandoned")
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        worker.close()
        db.dispose()


# --- vsss serve -------------------------------------------------------------------------------


def _listen(host: str, port: int) -> socket.socket:
    """The server's listening socket, bound here so that a taken port is a clear error."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as err:
        sock.close()
        reason = (
            "the port is in use" if err.errno == errno.EADDRINUSE else (err.strerror or str(err))
        )
        raise fail(f"cannot listen on {host}:{port}: {reason}") from None
    return sock


def _url(host: str, port: int) -> str:
    host = "127.0.0.1" if host in _WILDCARD_HOSTS else host
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


class _WorkerChild:
    """The tournament worker as a child process: started, restarted if it dies, stopped."""

    def __init__(self, workers: int | None) -> None:
        self.command = [sys.executable, "-m", "cli", "worker", "--exit-with-parent"]
        if workers is not None:
            self.command += ["--workers", str(workers)]
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self.process = self._spawn()
        threading.Thread(target=self._watch, name="vsss-worker-watch", daemon=True).start()

    def _spawn(self) -> subprocess.Popen:
        # its own session: a terminal's Ctrl-C reaches serve only, which then stops the
        # worker with one SIGTERM (so its batches in flight finish)
        return subprocess.Popen(self.command, start_new_session=True)

    def _watch(self) -> None:
        while True:
            code = self.process.wait()
            if self._stopping.wait(WORKER_RESTART_WAIT_S):
                return
            with self._lock:
                if self._stopping.is_set():
                    return
                console.print(f"[red]the tournament worker exited ({code}); restarting it[/]")
                self.process = self._spawn()

    def stop(self) -> None:
        """SIGTERM, then wait for its batches in flight; kill it past the wait or on Ctrl-C."""
        with self._lock:
            self._stopping.set()
            process = self.process
        if process.poll() is not None:
            return
        process.terminate()
        try:
            try:
                process.wait(2.0)
            except subprocess.TimeoutExpired:
                console.print("stopping the tournament worker (its batches in flight finish)")
                process.wait(WORKER_STOP_WAIT_S)
        except (subprocess.TimeoutExpired, KeyboardInterrupt):
            # its claims die with it; the next worker releases them and resumes
            process.kill()
            process.wait()


def serve_command(
    host: Annotated[str, typer.Option(help="address to listen on")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="HTTP port", min=0, max=65535)] = 8000,
    workers: Annotated[
        int | None, typer.Option(help="the tournament worker's processes (default: cores)")
    ] = None,
    worker: Annotated[
        bool, typer.Option("--worker/--no-worker", help="run the tournament worker beside it")
    ] = True,
    viewer: Annotated[
        bool, typer.Option("--viewer/--no-viewer", help="serve the Rerun web viewer")
    ] = True,
) -> None:
    """The web service: pages, the JSON API (/docs), replays in the Rerun web viewer, and
    the tournament worker that plays what is scheduled. Ctrl-C stops everything."""
    check_workers(workers)
    serve(host=host, port=port, workers=workers, worker=worker, viewer=viewer)


def serve(
    *,
    host: str,
    port: int,
    workers: int | None = None,
    worker: bool = True,
    viewer: bool = True,
    on_listening: Callable[[str], None] | None = None,
) -> None:
    """Run the web service until Ctrl-C or SIGTERM (`vsss serve`): the app (with the Rerun
    web viewer under /viewer/, unless `viewer` is False) and the worker child;
    `on_listening(url)` is called in a thread of its own once the server answers (`vsss demo
    --serve` schedules its league there)."""
    import uvicorn

    from web.app import create_app

    open_league().dispose()  # migrate once, here, before the worker and the app open it
    sock = _listen(host, port)
    viewer_url = _start_viewer() if viewer else None
    child = _WorkerChild(workers) if worker else None
    app = create_app(viewer_url=viewer_url)
    server = uvicorn.Server(uvicorn.Config(app, host=host, port=sock.getsockname()[1]))
    url = _url(host, sock.getsockname()[1])
    console.print(f"serving on {url}", markup=False)
    if on_listening is not None:

        def when_started() -> None:
            while not server.started and not server.should_exit:
                time.sleep(0.05)
            if server.started:
                on_listening(url)

        threading.Thread(target=when_started, name="vsss-on-listening", daemon=True).start()
    # uvicorn re-raises the signal that stopped it once it has shut down: SIGTERM's default
    # would end the process before the worker is stopped, so it raises KeyboardInterrupt too
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:
        pass
    finally:
        if child is not None:
            child.stop()
        sock.close()


def _start_viewer() -> str:
    from web.viewer import start_web_viewer

    return start_web_viewer()
