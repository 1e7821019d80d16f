"""`vsss worker` (the tournament worker) and `vsss serve` (the web service beside it).

`vsss serve` runs the FastAPI app with uvicorn in this process (the Rerun web viewer's
files served by the app itself, under /viewer/), or with `--web-processes N` in N uvicorn
worker processes that share its listening socket, and the tournament worker as a child process
(`python -m cli worker`), restarted if it dies; it stops the worker when it exits. The worker
plays the standing ladder (`league.ladder`) in the gaps between tournaments unless
`--no-ladder` is given.
"""

from __future__ import annotations

import contextlib
import errno
import http.client
import logging
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Annotated

import typer

from cli.common import ExecutorKind, check_workers, console, fail, one_line, open_league

if TYPE_CHECKING:
    from league.db import Database

RAY_ADDRESS_ENV = "VSSS_RAY_ADDRESS"

WORKER_STOP_WAIT_S = 60.0  # the worker finishes its batches in flight before it exits
WORKER_RESTART_WAIT_S = 5.0
_WILDCARD_HOSTS = ("", "0.0.0.0", "::")
SERVED_APP = "web.app:create_served_app"  # what each of --web-processes N imports
LISTENING_POLL_S = 0.05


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
    ladder: Annotated[
        bool,
        typer.Option(
            "--ladder/--no-ladder", help="play the standing ladder in the gaps between tournaments"
        ),
    ] = True,
    exit_with_parent: Annotated[bool, typer.Option(hidden=True)] = False,
) -> None:
    """Play stored tournaments (pending, or left running by a runner that died) as they
    come, and the standing ladder in the gaps (unless --no-ladder). SIGTERM or Ctrl-C stops
    it after the batches in flight; a second one at once."""
    run_worker(
        ctx, workers=workers, executor=executor, address=address, poll=poll, once=once,
        batch_size=batch_size, ladder=ladder, exit_with_parent=exit_with_parent,
    )  # fmt: skip


def run_worker(
    ctx: typer.Context,
    *,
    workers: int | None,
    executor: ExecutorKind,
    address: str | None,
    poll: float,
    once: bool,
    batch_size: int,
    ladder: bool,
    exit_with_parent: bool = False,
    on_start: Callable[[Database], None] | None = None,
) -> None:
    """`vsss worker` (and `vsss ladder run`): check the options, then run a
    `TournamentDaemon` until a signal stops it (or, with `once`, what is runnable now);
    `on_start(db)` is called once the league is open and the executor started."""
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
            ladder=ladder,
        )
    except Exception as err:  # Ray missing, its cluster unreachable, ...
        db.dispose()
        raise fail(f"cannot start the {executor.value} executor: {one_line(err)}") from None
    if on_start is not None:
        try:
            on_start(db)
        except BaseException:
            worker.close()
            db.dispose()
            raise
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
    # proto named: asyncio turns Nagle off (TCP_NODELAY) only on sockets whose proto is
    # IPPROTO_TCP, and accepted connections inherit it; with proto 0 every response on a
    # kept-alive connection waited ~40 ms for the client's delayed ACK
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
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


def _local_host(host: str) -> str:
    """Where this machine reaches a server listening on `host`."""
    return "127.0.0.1" if host in _WILDCARD_HOSTS else host


def _url(host: str, port: int) -> str:
    host = _local_host(host)
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def _answers(host: str, port: int) -> bool:
    """Whether an HTTP server on host:port answers a request (any status)."""
    connection = http.client.HTTPConnection(_local_host(host), port, timeout=5.0)
    try:
        connection.request("GET", "/openapi.json")
        connection.getresponse().read()
        return True
    except (OSError, http.client.HTTPException):  # refused (none listens yet), reset, ...
        return False
    finally:
        connection.close()


class _WorkerChild:
    """The tournament worker as a child process: started, restarted if it dies, stopped."""

    def __init__(self, workers: int | None, *, ladder: bool = True) -> None:
        self.command = [sys.executable, "-m", "cli", "worker", "--exit-with-parent"]
        if workers is not None:
            self.command += ["--workers", str(workers)]
        if not ladder:
            self.command.append("--no-ladder")
        self._lock = threading.Lock()
        self._stopping = threading.Event()
        self.process = self._spawn()
        threading.Thread(target=self._watch, name="vsss-worker-watch", daemon=True).start()

    def _spawn(self) -> subprocess.Popen:
        from web.app import VIEWER_URL_ENV

        # its own session: a terminal's Ctrl-C reaches serve only, which then stops the
        # worker with one SIGTERM (so its batches in flight finish); the web processes'
        # variable is theirs alone
        env = {k: v for k, v in os.environ.items() if k != VIEWER_URL_ENV}
        return subprocess.Popen(self.command, start_new_session=True, env=env)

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
    web_processes: Annotated[
        int,
        typer.Option(
            help="web server processes sharing the port (pages rendered on several cores)"
        ),
    ] = 1,
    ladder: Annotated[
        bool,
        typer.Option(
            "--ladder/--no-ladder",
            help="the worker plays the standing ladder in the gaps between tournaments",
        ),
    ] = True,
) -> None:
    """The web service: pages, the JSON API (/docs), replays in the Rerun web viewer, and
    the tournament worker that plays what is scheduled and, in the gaps, the standing
    ladder whose board is the home page (--no-ladder: tournaments only). Ctrl-C stops
    everything."""
    check_workers(workers)
    if web_processes < 1:
        raise typer.BadParameter("web processes must be at least 1", param_hint="--web-processes")
    serve(
        host=host,
        port=port,
        workers=workers,
        worker=worker,
        viewer=viewer,
        web_processes=web_processes,
        ladder=ladder,
    )


def serve(
    *,
    host: str,
    port: int,
    workers: int | None = None,
    worker: bool = True,
    viewer: bool = True,
    web_processes: int = 1,
    ladder: bool = True,
    on_listening: Callable[[str], None] | None = None,
) -> None:
    """Run the web service until Ctrl-C or SIGTERM (`vsss serve`): the app (with the Rerun
    web viewer under /viewer/, unless `viewer` is False), in this process or in
    `web_processes` uvicorn worker processes sharing one socket, and the one worker child
    (playing the ladder too unless `ladder` is False);
    `on_listening(url)` is called in a thread of its own once the server answers (`vsss demo
    --serve` schedules its league there)."""
    if web_processes < 1:
        raise ValueError(f"web_processes must be at least 1, not {web_processes}")
    open_league().dispose()  # migrate once, here, before the worker and the app open it
    sock = _listen(host, port)
    viewer_url = _start_viewer() if viewer else None
    child = _WorkerChild(workers, ladder=ladder) if worker else None
    url = _url(host, sock.getsockname()[1])
    console.print(f"serving on {url}", markup=False)
    # uvicorn re-raises the signal that stopped it once it has shut down: SIGTERM's default
    # would end the process before the worker is stopped, so it raises KeyboardInterrupt too
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        if web_processes == 1:
            _serve_here(sock, host=host, viewer_url=viewer_url, on_listening=on_listening)
        else:
            _serve_in_processes(
                sock,
                host=host,
                processes=web_processes,
                viewer_url=viewer_url,
                on_listening=on_listening,
            )
    except KeyboardInterrupt:
        pass
    finally:
        if child is not None:
            child.stop()
        sock.close()


def _serve_here(
    sock: socket.socket,
    *,
    host: str,
    viewer_url: str | None,
    on_listening: Callable[[str], None] | None,
) -> None:
    """One uvicorn server in this process, until a signal stops it."""
    import uvicorn

    from web.app import create_app

    port = sock.getsockname()[1]
    app = create_app(viewer_url=viewer_url)
    server = uvicorn.Server(uvicorn.Config(app, host=host, port=port))
    if on_listening is not None:

        def when_started() -> None:
            while not server.started and not server.should_exit:
                time.sleep(LISTENING_POLL_S)
            if server.started:
                on_listening(_url(host, port))

        threading.Thread(target=when_started, name="vsss-on-listening", daemon=True).start()
    server.run(sockets=[sock])


def _serve_in_processes(
    sock: socket.socket,
    *,
    host: str,
    processes: int,
    viewer_url: str | None,
    on_listening: Callable[[str], None] | None,
) -> None:
    """`processes` uvicorn servers in worker processes (uvicorn's Multiprocess supervisor:
    spawned, each with its own app from `SERVED_APP`, sharing `sock`; one that dies is
    replaced), until a signal stops them all. SystemExit(3) if they could not start."""
    import uvicorn
    from uvicorn.config import STARTUP_FAILURE
    from uvicorn.supervisors import Multiprocess
    from uvicorn.supervisors.multiprocess import SIGNALS

    from web.app import VIEWER_URL_ENV

    port = sock.getsockname()[1]
    config = uvicorn.Config(SERVED_APP, factory=True, workers=processes, host=host, port=port)
    # the supervisor sets its handlers for good (SIGINT and SIGTERM stop it, SIGHUP replaces
    # the processes one by one, SIGTTIN/SIGTTOU add or remove one): ours come back after it,
    # so that a second Ctrl-C while the worker finishes its batches kills it, as it does
    # after one server
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    try:
        # spawned processes inherit the environment, replacements too: set for the whole run
        with _environment(VIEWER_URL_ENV, viewer_url or ""):
            supervisor = Multiprocess(config, sockets=[sock])
            if on_listening is not None:
                stopped = supervisor.should_exit

                def when_answering() -> None:
                    while not stopped.is_set():
                        if _answers(host, port):
                            on_listening(_url(host, port))
                            return
                        stopped.wait(LISTENING_POLL_S)

                threading.Thread(
                    target=when_answering, name="vsss-on-listening", daemon=True
                ).start()
            supervisor.run()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if any(p.exitcode == STARTUP_FAILURE for p in supervisor.processes):
        raise SystemExit(STARTUP_FAILURE)  # uvicorn has logged why


@contextlib.contextmanager
def _environment(name: str, value: str) -> Iterator[None]:
    """`os.environ[name] = value` inside the block, as it was after."""
    before = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = before


def _start_viewer() -> str:
    from web.viewer import start_web_viewer

    return start_web_viewer()
