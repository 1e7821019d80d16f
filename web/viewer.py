"""The Rerun web viewer, served locally from the installed rerun-sdk (no CDN)."""

from __future__ import annotations

DEFAULT_VIEWER_PORT = 9090


def start_web_viewer(*, port: int = DEFAULT_VIEWER_PORT, host: str = "127.0.0.1") -> str:
    """Serve the viewer's web assets on `port` (in this process, in the background) and
    return its URL; the match page points it at a replay with `?url=...`."""
    import rerun as rr

    rr.serve_web_viewer(web_port=port, open_browser=False)
    return f"http://{host}:{port}"
