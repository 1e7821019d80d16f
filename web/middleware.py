"""The HTTP layer's guards, as pure ASGI middleware (they see the body as it streams in,
which `@app.middleware("http")` would not): a body-size limit per route, HEAD answered as
GET without the body, and the security headers on every response.

`web.app.create_app` stacks them, outermost first: HeadAsGet (so that a HEAD gets the very
headers its GET would), SecurityHeaders, BodyLimit.

The pages have no script (`script-src 'none'`), but for two kinds: the API docs, and the
Rerun web viewer under `/viewer/` (`viewer_policy`), which the match pages frame.
"""

from __future__ import annotations

import base64
import hashlib
import re
from collections.abc import Callable, Sequence
from urllib.parse import urlsplit

from starlette.datastructures import MutableHeaders
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from league.settings import get_settings

UPLOAD_PATHS = ("/api/agents", "/agents/upload")
UPLOAD_OVERHEAD_BYTES = 64 * 1024  # multipart boundaries, part headers and the token field

ErrorResponder = Callable[[Request, int, str], Response]


class BodyTooLarge(HTTPException):
    """Raised from `receive` once a body passes its route's limit. FastAPI re-raises an
    HTTPException met while it reads a body, so the app's own handler answers the 413."""

    def __init__(self, message: str) -> None:
        super().__init__(status_code=413, detail=message)


def route_path(scope: Scope) -> str:
    """The request's path below the app's root path (what the router matches)."""
    path, root = scope.get("path", ""), scope.get("root_path", "")
    return path[len(root) :] if root and path.startswith(root) else path


def body_limit(scope: Scope) -> tuple[int, str]:
    """The most bytes the request's body may have, and the 413 message past it: a bundle
    upload takes `max_upload_bytes` (plus its form's overhead), anything else
    `max_request_bytes`."""
    settings = get_settings()
    if scope.get("method") == "POST" and route_path(scope) in UPLOAD_PATHS:
        limit = settings.max_upload_bytes
        return limit + UPLOAD_OVERHEAD_BYTES, f"the upload is over the limit of {limit:,} bytes"
    limit = settings.max_request_bytes
    return limit, f"the request body is over the limit of {limit:,} bytes"


class BodyLimit:
    """Refuse a request body past its route's limit (`body_limit`) with a 413, before
    anything parses it or checks a token: a `Content-Length` over the limit is answered
    before one byte is read; a body without one (chunked) is cut off as soon as the bytes
    read pass the limit. `error` renders the 413 (web.app.error_response)."""

    def __init__(self, app: ASGIApp, *, error: ErrorResponder) -> None:
        self.app = app
        self.error = error

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit, message = body_limit(scope)
        length = _content_length(scope)
        if length is not None and length > limit:
            await self._refuse(scope, f"{message} (it announces {length:,})", send)
            return
        received = 0
        started = False

        async def limited_receive() -> Message:
            nonlocal received
            if received > limit:  # the app asked again after the refusal
                raise BodyTooLarge(message)
            msg = await receive()
            if msg["type"] == "http.request":
                received += len(msg.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(message)
            return msg

        async def tracking_send(msg: Message) -> None:
            nonlocal started
            started = started or msg["type"] == "http.response.start"
            await send(msg)

        try:
            await self.app(scope, limited_receive, tracking_send)
        except BodyTooLarge as err:  # it escaped the app's handlers: answer it here
            if started:
                raise
            await self._refuse(scope, err.detail, send)

    async def _refuse(self, scope: Scope, message: str, send: Send) -> None:
        async def no_body() -> Message:  # the error page must not read what was refused
            return {"type": "http.disconnect"}

        response = self.error(Request(scope, no_body), 413, message)
        await response(scope, no_body, send)


def _content_length(scope: Scope) -> int | None:
    for key, value in scope.get("headers", ()):
        if key == b"content-length":
            return int(value) if value.isdigit() else None
    return None


class HeadAsGet:
    """Answer HEAD on every GET route: the request goes on as a GET and the response keeps
    its status and headers (Content-Length included) but sends no body. FastAPI's routes
    answer only the methods they name, so HEAD / would be a 405."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "HEAD":
            await self.app(scope, receive, send)
            return
        sent_end = False

        async def headers_only(msg: Message) -> None:
            nonlocal sent_end
            if msg["type"] == "http.response.body":
                if sent_end or msg.get("more_body", False):
                    return
                sent_end = True
                msg = {"type": "http.response.body", "body": b"", "more_body": False}
            await send(msg)

        # a copy: the server reads its own scope's method to know it must send no body
        await self.app({**scope, "method": "GET"}, receive, headers_only)


# --- security headers -------------------------------------------------------------------------

_INLINE_SCRIPT = re.compile(rb"<script>(.*?)</script>", re.DOTALL)


def content_security_policy(
    *, frame_origin: str | None, script_hashes: Sequence[str] | None = None
) -> str:
    """The policy: no script at all (the pages have none), or, given `script_hashes` (for
    the API docs), scripts from this origin and exactly the inline scripts of those hashes;
    styles from this origin and inline ones (the charts are inline SVG, and matplotlib's
    carries `<style>` and `style=""`); frames only from the replay viewer's origin; images
    from here or data: URLs; no plugins, no <base>, forms posted here only, and no framing of
    our pages by anyone."""
    if script_hashes is None:
        scripts = "'none'"
    else:
        scripts = " ".join(["'self'", *(f"'sha256-{h}'" for h in script_hashes)])
    frames = frame_origin or "'none'"
    return "; ".join(
        [
            "default-src 'self'",
            f"script-src {scripts}",
            "style-src 'self' 'unsafe-inline'",
            "img-src 'self' data:",
            "worker-src 'self' blob:",  # ReDoc's search runs in a worker made from a blob
            f"frame-src {frames}",
            "object-src 'none'",
            "base-uri 'none'",
            "form-action 'self'",
            "frame-ancestors 'none'",
        ]
    )


def viewer_policy(script_hashes: Sequence[str]) -> str:
    """The Rerun web viewer's page (`/viewer/`, framed by the match pages of this origin):
    its own script file, exactly its inline scripts (by hash) and WebAssembly; fetches (the
    wasm, the replay) from this origin only, which also refuses its telemetry and any other
    request abroad; fonts from here or data: URLs; framed by this origin's pages only."""
    scripts = " ".join(["'self'", "'wasm-unsafe-eval'", *(f"'sha256-{h}'" for h in script_hashes)])
    return "; ".join(
        [
            "default-src 'self'",
            f"script-src {scripts}",
            "style-src 'self' 'unsafe-inline'",
            "img-src 'self' data: blob:",
            "font-src 'self' data:",
            "connect-src 'self'",
            "worker-src 'self' blob:",
            "frame-src 'none'",
            "object-src 'none'",
            "base-uri 'none'",
            "form-action 'none'",
            "frame-ancestors 'self'",
        ]
    )


def viewer_origin(viewer_url: str | None) -> str | None:
    """scheme://host[:port] of the Rerun web viewer the match pages embed, if any; `'self'`
    for the app's own (a path such as `/viewer/`)."""
    if not viewer_url:
        return None
    if viewer_url.startswith("/"):
        return "'self'"
    parts = urlsplit(viewer_url)
    return f"{parts.scheme}://{parts.netloc}" if parts.scheme and parts.netloc else None


def script_hashes(html: bytes) -> list[str]:
    """The base64 sha256 of each inline `<script>` in a page, as CSP names them."""
    return [
        base64.b64encode(hashlib.sha256(body).digest()).decode()
        for body in _INLINE_SCRIPT.findall(html)
    ]


def set_security_headers(
    headers: MutableHeaders, *, policy: str, frame_options: str = "DENY"
) -> None:
    """Add the headers every response carries (web.app's 500 handler calls it too: the
    server-error middleware answers outside this module's)."""
    headers["Content-Security-Policy"] = policy
    headers["X-Content-Type-Options"] = "nosniff"
    headers["X-Frame-Options"] = frame_options  # frame-ancestors, for browsers that lack it
    headers["Referrer-Policy"] = "same-origin"


class SecurityHeaders:
    """Set the security headers on every response. The pages in `script_pages` (the API
    docs: Swagger UI and ReDoc) are read whole, small as they are, and get a policy that
    allows exactly their inline scripts, by hash; so do the viewer's pages
    (`viewer_pages`), with `viewer_policy`, and may be framed by this origin; every other
    response gets the policy without script."""

    def __init__(
        self,
        app: ASGIApp,
        *,
        viewer_url: str | None,
        script_pages: Sequence[str] = (),
        viewer_pages: Sequence[str] = (),
    ) -> None:
        self.app = app
        self.frame_origin = viewer_origin(viewer_url)
        self.policy = content_security_policy(frame_origin=self.frame_origin)
        self.script_pages = frozenset(script_pages)
        self.viewer_pages = frozenset(viewer_pages)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = route_path(scope)
        if path in self.script_pages or path in self.viewer_pages:
            await self._with_script_hashes(scope, receive, send, viewer=path in self.viewer_pages)
            return

        async def with_headers(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                set_security_headers(MutableHeaders(scope=msg), policy=self.policy)
            await send(msg)

        await self.app(scope, receive, with_headers)

    async def _with_script_hashes(
        self, scope: Scope, receive: Receive, send: Send, *, viewer: bool = False
    ) -> None:
        start: Message | None = None
        body = bytearray()

        async def hold_until_whole(msg: Message) -> None:
            nonlocal start
            if msg["type"] == "http.response.start":
                start = msg
                return
            if msg["type"] != "http.response.body" or start is None:
                await send(msg)
                return
            body.extend(msg.get("body", b""))
            if msg.get("more_body", False):
                return
            hashes = script_hashes(bytes(body))
            if viewer:
                policy, framing = viewer_policy(hashes), "SAMEORIGIN"
            else:
                policy = content_security_policy(
                    frame_origin=self.frame_origin, script_hashes=hashes
                )
                framing = "DENY"
            set_security_headers(MutableHeaders(scope=start), policy=policy, frame_options=framing)
            await send(start)
            await send({"type": "http.response.body", "body": bytes(body), "more_body": False})

        await self.app(scope, receive, hold_until_whole)
