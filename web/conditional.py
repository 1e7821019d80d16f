"""Conditional GET: every page and JSON read carries an ETag, and a client that sends it back
in `If-None-Match` gets `304 Not Modified` with no body.

Two ways, one contract:

- **By version, before any work.** The busy pages (the leaderboard, a tournament, a match, an
  agent) and their JSON compute their ETag from the league's versions (the stored board's,
  the tournament's, the match's, the agent's; see `web.views`) and call `conditional`, so a
  revalidation costs the version's query and nothing else.
- **By content, for the rest** (`ConditionalGet`, an ASGI middleware): a GET answered `200`
  with HTML or JSON and no ETag of its own gets a weak ETag of its body, and the middleware
  answers `304` when it matches. The page is still built, but nothing is sent.

Either way the response says `Cache-Control: no-cache`: a browser keeps it, and asks again
(with its ETag) each time, so a visitor never sees a board older than the server's.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from importlib import resources

from starlette.datastructures import Headers, MutableHeaders
from starlette.requests import Request
from starlette.responses import Response
from starlette.types import ASGIApp, Message, Receive, Scope, Send

CACHE_CONTROL = "no-cache"
# bodies held to hash, at most (a larger one goes out as it is, without an ETag)
MAX_HASHED_BYTES = 4 * 1024 * 1024
_TAGGED_TYPES = ("text/html", "application/json")


def _build_id() -> str:
    """The app's code as far as a page's bytes depend on it (its templates and stylesheet), so
    a new release never answers 304 for a page the old one built."""
    digest = hashlib.blake2b(digest_size=8)
    root = resources.files("web")
    for folder in ("templates", "static"):
        stack = [root / folder]
        while stack:
            for item in sorted(stack.pop().iterdir(), key=lambda p: p.name):
                if item.is_dir():
                    stack.append(item)
                elif item.is_file():
                    digest.update(item.name.encode())
                    digest.update(item.read_bytes())
    return digest.hexdigest()


BUILD = _build_id()


def etag(*parts: object) -> str:
    """A strong ETag (quoted) for a response fixed by `parts` (and this build)."""
    digest = hashlib.blake2b(repr((BUILD, *parts)).encode(), digest_size=16).hexdigest()
    return f'"{digest}"'


def _opaque(tag: str) -> str:
    tag = tag.strip()
    return tag[2:] if tag.startswith("W/") else tag


def client_has(headers: Headers, tag: str) -> bool:
    """Whether `If-None-Match` names `tag` (weak comparison, as RFC 9110 says for GET), or is
    `*`."""
    sent = headers.get("if-none-match")
    if not sent:
        return False
    if sent.strip() == "*":
        return True
    return _opaque(tag) in {_opaque(t) for t in sent.split(",")}


def not_modified(tag: str) -> Response:
    return Response(status_code=304, headers={"ETag": tag, "Cache-Control": CACHE_CONTROL})


def tagged(response: Response, tag: str) -> Response:
    """`response` with its ETag and `Cache-Control: no-cache`."""
    response.headers["ETag"] = tag
    response.headers["Cache-Control"] = CACHE_CONTROL
    return response


def check(request: Request, response: Response, tag: str) -> Response | None:
    """For a JSON route that returns data: a 304 to return if the client holds `tag`, else
    None, with `response` (the route's injected one) tagged."""
    if client_has(request.headers, tag):
        return not_modified(tag)
    tagged(response, tag)
    return None


def conditional(request: Request, tag: str, build: Callable[[], Response]) -> Response:
    """A 304 if the client holds `tag`, else `build()` tagged (an error response, not 200,
    goes out untagged)."""
    if client_has(request.headers, tag):
        return not_modified(tag)
    response = build()
    return tagged(response, tag) if response.status_code == 200 else response


class ConditionalGet:
    """A weak ETag of the body on every untagged 200 HTML or JSON answer to a GET, and a 304
    for a client that holds it (see the module docstring)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "GET":
            await self.app(scope, receive, send)
            return
        request_headers = Headers(scope=scope)
        start: Message | None = None
        body = bytearray()
        passing = False  # not ours to tag: messages go through as they come

        async def hold(msg: Message) -> None:
            nonlocal start, passing
            if passing:
                await send(msg)
                return
            if msg["type"] == "http.response.start":
                headers = Headers(raw=msg.get("headers", []))
                kind = headers.get("content-type", "")
                if msg["status"] != 200 or "etag" in headers or not kind.startswith(_TAGGED_TYPES):
                    passing = True
                    await send(msg)
                else:
                    start = msg
                return
            if msg["type"] != "http.response.body" or start is None:
                await send(msg)
                return
            body.extend(msg.get("body", b""))
            if msg.get("more_body", False):
                if len(body) > MAX_HASHED_BYTES:  # too big to hold: send it as it is
                    passing = True
                    await send(start)
                    await send({"type": "http.response.body", "body": bytes(body),
                                "more_body": True})  # fmt: skip
                return
            digest = hashlib.blake2b(bytes(body), digest_size=16).hexdigest()
            tag = f'W/"{digest}"'
            if client_has(request_headers, tag):
                response = not_modified(tag)
                await response(scope, receive, send)
                return
            headers = MutableHeaders(scope=start)
            headers["ETag"] = tag
            headers.setdefault("Cache-Control", CACHE_CONTROL)
            await send(start)
            await send({"type": "http.response.body", "body": bytes(body), "more_body": False})

        await self.app(scope, receive, hold)
