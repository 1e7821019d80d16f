"""The Rerun web viewer, served by the app itself under `/viewer/` (same origin as the
replays it opens: no CORS, one port), from the installed rerun-sdk (no CDN).

rerun-sdk 0.41 keeps the viewer's files inside its compiled extension and hands them out only
through `rr.serve_web_viewer`, a small HTTP server with no way to stop it. So, once per rerun
version, a short-lived subprocess starts that server on a free loopback port, downloads the
few files the viewer needs (`VIEWER_FILES`, nothing else) and exits; the files are kept under
`<data dir>/viewer/<rerun version>/` and served from there as static files. The copy of
`index.html` loses its links to Google Fonts and the rerun.io analytics snippet (the viewer
falls back to its own fonts), so a page works offline; the viewer's own requests abroad
(telemetry) are refused by the page's Content-Security-Policy (`connect-src 'self'`).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

VIEWER_PATH = "/viewer/"

# file -> media type: what index.html loads (the script, the wasm, the icons, the service
# worker it may register), and nothing else is ever asked of the viewer server or served
VIEWER_FILES = {
    "index.html": "text/html; charset=utf-8",
    "re_viewer.js": "text/javascript; charset=utf-8",
    "re_viewer_bg.wasm": "application/wasm",
    "favicon.ico": "image/x-icon",
    "apple-touch-icon.png": "image/png",
    "sw.js": "text/javascript; charset=utf-8",
}
COMPLETE_MARK = ".complete"
EXTRACT_TIMEOUT_S = 120.0

# what index.html fetches from other origins: the Google Fonts links and, on app.rerun.io
# only, an analytics script
_FONT_LINKS = re.compile(
    r"\s*<link\s+rel=\"preconnect\"[^>]*>|\s*<link\s+href=\"https://fonts\.googleapis\.com[^>]*>",
    re.DOTALL,
)
_ANALYTICS = re.compile(
    r"\s*if \(window\.location\.hostname == \"app\.rerun\.io\"\) \{.*?\n      \}\n", re.DOTALL
)


class ViewerUnavailable(RuntimeError):
    """The viewer's files could not be had from the installed rerun-sdk."""


def rerun_version() -> str:
    from importlib.metadata import version

    return version("rerun-sdk")


def offline_index(html: str) -> str:
    """The viewer's index.html without its requests to other origins."""
    return _ANALYTICS.sub("\n", _FONT_LINKS.sub("", html))


class ViewerAssets:
    """The viewer's files under `root/<rerun version>/`, extracted on first use (one
    extraction at a time, across the processes sharing the directory: the others wait for it
    and use its copy)."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._lock = threading.Lock()

    @property
    def directory(self) -> Path:
        return self.root / rerun_version()

    def file(self, name: str) -> Path:
        """The path of one of `VIEWER_FILES`, extracting them all first if need be."""
        if name not in VIEWER_FILES:
            raise KeyError(name)
        return self.ensure() / name

    def ensure(self) -> Path:
        target = self.directory
        if (target / COMPLETE_MARK).exists():
            return target
        with self._lock:
            self.root.mkdir(parents=True, exist_ok=True)
            # one extraction at a time across processes too (`vsss serve --web-processes`):
            # none may remove a copy that another process has just put in place
            with (self.root / ".lock").open("a") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)
                if not (target / COMPLETE_MARK).exists():
                    self._extract(target)
        return target

    def _extract(self, target: Path) -> None:
        target.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{target.name}-"))
        os.chmod(staging, 0o755)  # mkdtemp's 0700 would hide the files from a web server's user
        try:
            done = subprocess.run(
                [sys.executable, "-m", "web.viewer", str(staging)],
                capture_output=True,
                text=True,
                timeout=EXTRACT_TIMEOUT_S,
            )
            if done.returncode != 0:
                reason = (done.stderr.strip().splitlines() or ["no reason given"])[-1]
                raise ViewerUnavailable(f"cannot extract the Rerun web viewer: {reason}")
            index = staging / "index.html"
            index.write_text(offline_index(index.read_text(encoding="utf-8")), encoding="utf-8")
            (staging / COMPLETE_MARK).write_text(rerun_version())
            try:
                os.replace(staging, target)
            except OSError:  # another process put a complete copy there first
                if not (target / COMPLETE_MARK).exists():
                    shutil.rmtree(target, ignore_errors=True)
                    os.replace(staging, target)
        except subprocess.TimeoutExpired:
            raise ViewerUnavailable("extracting the Rerun web viewer took too long") from None
        finally:
            shutil.rmtree(staging, ignore_errors=True)


def start_web_viewer() -> str:
    """The viewer's URL for the match pages: `VIEWER_PATH`, served by the app itself on its
    own origin (`web.app.create_app` keeps the files' `ViewerAssets` on `app.state` and
    extracts them at start-up, in the background, so that the first visitor does not
    wait)."""
    return VIEWER_PATH


def prepare_in_background(assets: ViewerAssets) -> None:
    """Extract the viewer's files now, in a thread (a failure shows on the first request)."""

    def ensure() -> None:
        with contextlib.suppress(ViewerUnavailable, OSError):
            assets.ensure()

    threading.Thread(target=ensure, name="vsss-viewer-files", daemon=True).start()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _download(dest: Path) -> None:
    """(In the extraction subprocess.) Serve the viewer on a free loopback port and save
    `VIEWER_FILES` into `dest`; the server goes with this process."""
    import httpx2
    import rerun as rr

    port = _free_port()
    rr.serve_web_viewer(web_port=port, open_browser=False)
    deadline = time.monotonic() + 30.0
    with httpx2.Client(base_url=f"http://127.0.0.1:{port}", timeout=30.0) as client:
        for name in VIEWER_FILES:
            while True:
                try:
                    response = client.get(f"/{name}")
                    break
                except httpx2.TransportError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)
            response.raise_for_status()
            (dest / name).write_bytes(response.content)


if __name__ == "__main__":
    _download(Path(sys.argv[1]))
