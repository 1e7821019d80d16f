"""The HTTP layer against a hostile client (issue 17): request bodies are counted as they stream
in and refused with a 413 past their route's limit, before any parsing or token check; no
upload is spooled to a file; every response carries the security headers; a 405 names the
methods the path takes; HEAD is answered on every GET route.

The attacks are driven through the ASGI interface itself (`asgi_request`), feeding the body in
chunks from a generator and counting what the app pulls from `receive`: Starlette's
TestClient reads a streamed body whole before it calls the app, which would hide the very
thing under test."""

from __future__ import annotations

import base64
import hashlib
import re
import tempfile
import tracemalloc
from collections.abc import Iterator

import anyio
import pytest
from fastapi.testclient import TestClient

from web.app import create_app
from web.deps import get_database

MB = 1024 * 1024
UPLOAD_LIMIT = 2 * MB  # tests/web/conftest.py's VSSS_MAX_UPLOAD_BYTES
REQUEST_LIMIT = 64 * 1024  # the default max_request_bytes
CHUNK = 64 * 1024
BOUNDARY = "vsss-boundary"
FILE_PART_TAIL = f"\r\n--{BOUNDARY}--\r\n".encode()
FILE_PART_HEAD = (
    f"--{BOUNDARY}\r\n"
    'Content-Disposition: form-data; name="bundle"; filename="team.zip"\r\n'
    "Content-Type: application/zip\r\n\r\n"
).encode()
MULTIPART = f"multipart/form-data; boundary={BOUNDARY}"


class Pulled:
    """A request body of `head`, about `total` filler bytes and `tail`, and the bytes of it
    the app took from `receive`."""

    def __init__(self, head: bytes, total: int, *, tail: bytes = b"", chunk: int = CHUNK) -> None:
        self.head, self.total, self.tail, self.chunk = head, total, tail, chunk
        self.bytes = 0

    def chunks(self) -> Iterator[bytes]:
        yield self.head
        filler = b"A" * self.chunk
        for _ in range(self.total // self.chunk):
            yield filler
        yield self.tail


def asgi_request(
    app, method: str, path: str, *, headers: dict[str, str], body: Pulled | None = None
) -> tuple[int, dict[str, str], bytes]:
    """One request straight through the ASGI interface; the body streams in `body.chunk`
    pieces, counted into `body.bytes` as the app pulls them. (status, headers, body)."""
    chunks = body.chunks() if body is not None else iter(())
    status, response_headers, response_body = 0, {}, bytearray()

    piece = next(chunks, None)

    async def receive():
        nonlocal piece
        if piece is None:  # the whole body was read: the client waits for the answer
            return {"type": "http.disconnect"}
        message = {"type": "http.request", "body": piece}
        body.bytes += len(piece)
        piece = next(chunks, None)
        return {**message, "more_body": piece is not None}

    async def send(message):
        nonlocal status
        if message["type"] == "http.response.start":
            status = message["status"]
            response_headers.update(
                (k.decode().lower(), v.decode()) for k, v in message.get("headers", [])
            )
        elif message["type"] == "http.response.body":
            response_body.extend(message.get("body", b""))

    scope = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": method,
        "scheme": "http",
        "path": path,
        "raw_path": path.encode(),
        "root_path": "",
        "query_string": b"",
        "headers": [(k.lower().encode(), v.encode()) for k, v in headers.items()]
        + [(b"host", b"testserver")],
        "client": ("127.0.0.1", 50000),
        "server": ("testserver", 80),
        "state": {},
    }
    anyio.run(app, scope, receive, send)
    return status, response_headers, bytes(response_body)


# --- the body limit ---------------------------------------------------------------------------


@pytest.mark.parametrize(("path", "json_error"), [("/api/agents", True), ("/agents/upload", False)])
def test_a_chunked_200_mb_upload_without_a_token_is_refused_before_10_mb_is_read(
    web, path, json_error
):
    body = Pulled(FILE_PART_HEAD, 200 * MB, tail=FILE_PART_TAIL)
    status, headers, text = asgi_request(
        web.client.app, "POST", path, headers={"content-type": MULTIPART}, body=body
    )
    assert status == 413
    # cut off as soon as the limit is passed: at most one chunk past it
    assert UPLOAD_LIMIT < body.bytes <= UPLOAD_LIMIT + 64 * 1024 + 2 * CHUNK
    assert body.bytes < 10 * MB
    message = "the upload is over the limit of 2,097,152 bytes"
    if json_error:
        assert headers["content-type"] == "application/json"
        assert text.decode() == f'{{"detail":"{message}"}}'
    else:
        assert headers["content-type"].startswith("text/html")
        assert message in text.decode()


def test_a_content_length_over_the_limit_is_refused_before_one_byte_is_read(web):
    body = Pulled(FILE_PART_HEAD, 200 * MB, tail=FILE_PART_TAIL)
    headers = {"content-type": MULTIPART, "content-length": str(200 * MB + len(FILE_PART_HEAD))}
    status, _, text = asgi_request(
        web.client.app, "POST", "/api/agents", headers=headers, body=body
    )
    assert (status, body.bytes) == (413, 0)
    assert "over the limit of 2,097,152 bytes (it announces 209,715," in text.decode()


def test_a_400_mb_json_body_without_a_token_is_refused_without_the_memory_growing(web):
    body = Pulled(b'{"agents": ["', 400 * MB, tail=b'"]}')
    tracemalloc.start()
    try:
        status, _, text = asgi_request(
            web.client.app,
            "POST",
            "/api/tournaments",
            headers={"content-type": "application/json"},
            body=body,
        )
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert status == 413
    assert text == b'{"detail":"the request body is over the limit of 65,536 bytes"}'
    assert body.bytes <= REQUEST_LIMIT + CHUNK
    assert peak < 4 * MB  # a few chunks and the app's own allocations, not the body


@pytest.mark.parametrize("path", ["/tournaments/new", "/agents/1/delete", "/tournaments/1/cancel"])
def test_the_form_routes_refuse_an_oversized_body(web, path):
    body = Pulled(b"token=" + web.alice.encode() + b"&name=", 100 * MB)
    form = {"content-type": "application/x-www-form-urlencoded"}
    status, headers, text = asgi_request(web.client.app, "POST", path, headers=form, body=body)
    assert status == 413
    assert body.bytes <= REQUEST_LIMIT + CHUNK
    assert headers["content-type"].startswith("text/html")
    assert "the request body is over the limit of 65,536 bytes" in text.decode()
    # with a Content-Length, as a browser sends a form
    response = web.client.post(path, data={"token": web.alice, "name": "x" * 100_000})
    assert response.status_code == 413
    assert "over the limit of 65,536 bytes (it announces 100," in response.text


def test_a_get_with_a_body_is_held_to_the_request_limit(web):
    response = web.client.request("GET", "/api/agents", content=b"x" * (REQUEST_LIMIT + 1))
    assert response.status_code == 413
    assert web.client.request("GET", "/api/agents", content=b"x" * 100).status_code == 200


def test_an_upload_over_starlettes_1_mb_spool_writes_no_file(web, monkeypatch):
    """Starlette spools an uploaded file past 1 MB to the system's temporary directory (a
    TemporaryFile, anonymous on Linux: a directory listing would not show it). Uploads are
    kept in memory up to the limit the body check already enforces."""
    created = []
    real = tempfile.TemporaryFile

    def recording(*args, **kwargs):
        created.append(kwargs.get("dir"))
        return real(*args, **kwargs)

    monkeypatch.setattr(tempfile, "TemporaryFile", recording)
    payload = FILE_PART_HEAD + b"B" * int(1.9 * MB) + FILE_PART_TAIL
    api = web.client.post(
        "/api/agents", content=payload, headers={"content-type": MULTIPART, **web.auth("nope")}
    )
    assert api.status_code == 401
    page = web.client.post(
        "/agents/upload",
        files={"bundle": ("team.zip", b"B" * int(1.9 * MB), "application/zip")},
        data={"token": "nope"},
    )
    assert page.status_code == 401
    asgi_request(
        web.client.app,
        "POST",
        "/api/agents",
        headers={"content-type": MULTIPART},
        body=Pulled(FILE_PART_HEAD, 200 * MB, tail=FILE_PART_TAIL),
    )
    assert created == []
    assert not list((web.data_dir / "bundles").glob(".upload-*"))


def test_an_upload_within_the_limit_is_still_taken(web, bundle_zip):
    zip_path = bundle_zip("1.0.1")
    response = web.client.post(
        "/api/agents",
        files={"bundle": ("team.zip", zip_path.read_bytes(), "application/zip")},
        headers=web.auth(web.alice),
    )
    assert response.status_code == 201, response.text


# --- security headers -------------------------------------------------------------------------


def csp(response) -> dict[str, str]:
    """The Content-Security-Policy's directives, by name."""
    policy = response.headers["content-security-policy"]
    return dict(d.strip().split(" ", 1) for d in policy.split(";"))


def assert_security_headers(response) -> None:
    assert response.headers["x-content-type-options"] == "nosniff"
    assert response.headers["x-frame-options"] == "DENY"
    assert response.headers["referrer-policy"] == "same-origin"
    directives = csp(response)
    assert directives["frame-ancestors"] == "'none'"
    assert directives["object-src"] == "'none'"


@pytest.mark.parametrize(
    "path",
    [
        "/",
        "/agents",
        "/tournaments",
        "/api/agents",
        "/api/leaderboard",
        "/openapi.json",
        "/static/style.css",
        "/agents/999",
        "/api/agents/999",
        "/no/such/page",
    ],
)
def test_every_response_carries_the_security_headers(web, path):
    response = web.client.get(path)
    assert_security_headers(response)
    assert csp(response)["script-src"] == "'none'"  # the pages have no script
    assert csp(response)["frame-src"] == "'none'"  # no viewer on this app


def test_error_responses_carry_them_too(web):
    app = web.client.app

    @app.get("/api/boom")
    def boom():
        raise RuntimeError("a bug")

    responses = [
        web.client.get("/api/boom"),  # 500, answered outside the middleware
        web.client.put("/"),  # 405
        web.client.post("/api/tournaments", json={}, headers=web.auth(web.alice)),  # 422
        web.client.post("/api/tournaments", json={}),  # 401
        web.client.post("/api/tournaments", content=b"x" * 100_000),  # 413
    ]
    assert [r.status_code for r in responses] == [500, 405, 422, 401, 413]
    for response in responses:
        assert_security_headers(response)


def test_the_match_page_may_frame_the_replay_viewer_and_nothing_else(web, played):
    app = create_app(viewer_url="http://127.0.0.1:9090")
    app.dependency_overrides[get_database] = lambda: web.db
    with TestClient(app) as client:
        match_id = client.get("/api/matches").json()["items"][0]["id"]
        page = client.get(f"/matches/{match_id}")
    assert page.status_code == 200
    assert 'src="http://127.0.0.1:9090?url=' in page.text
    assert_security_headers(page)
    assert csp(page)["frame-src"] == "http://127.0.0.1:9090"
    assert csp(page)["script-src"] == "'none'"


def sha256(script: str) -> str:
    return "'sha256-" + base64.b64encode(hashlib.sha256(script.encode()).digest()).decode() + "'"


@pytest.mark.parametrize("path", ["/docs", "/redoc", "/docs/oauth2-redirect"])
def test_the_api_docs_may_run_their_own_scripts_and_only_those(web, path):
    response = web.client.get(path)
    assert response.status_code == 200
    assert_security_headers(response)
    inline = re.findall(r"<script>(.*?)</script>", response.text, re.DOTALL)
    assert csp(response)["script-src"].split() == ["'self'", *map(sha256, inline)]
    assert len(inline) == (0 if path == "/redoc" else 1)


# --- 405 and HEAD -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("method", "path", "allow"),
    [
        ("PUT", "/", "GET, HEAD"),
        ("POST", "/", "GET, HEAD"),
        ("PUT", "/api/agents", "GET, HEAD, POST"),
        ("DELETE", "/api/agents", "GET, HEAD, POST"),
        ("PUT", "/api/agents/1", "DELETE, GET, HEAD, PATCH"),
        ("PATCH", "/api/tournaments/1", "GET, HEAD"),
        ("GET", "/api/tournaments/1/cancel", "POST"),
        ("GET", "/agents/1/delete", "POST"),
        ("PUT", "/agents/1", "GET, HEAD"),
        ("PUT", "/static/style.css", "GET, HEAD"),
        ("POST", "/docs", "GET, HEAD"),
    ],
)
def test_a_405_names_the_methods_the_path_takes(web, method, path, allow):
    response = web.client.request(method, path)
    assert response.status_code == 405
    assert response.headers["allow"] == allow
    assert_security_headers(response)


def get_routes(app) -> list[str]:
    """Every GET path of the API schema, path parameters filled in with 1."""
    paths = app.openapi()["paths"]
    return [re.sub(r"\{[^}]+\}", "1", p) for p, ops in paths.items() if "get" in ops]


def test_head_is_answered_on_every_get_route_with_the_gets_headers_and_no_body(web, played):
    pages = ["/", "/leaderboard", "/agents", "/agents/1", "/tournaments", "/tournaments/1"]
    paths = [*get_routes(web.client.app), *pages, "/matches/1", "/docs", "/static/style.css"]
    assert len(paths) > 10
    for path in paths:
        get, head = web.client.get(path), web.client.head(path)
        assert head.status_code == get.status_code, path
        assert head.content == b"", path
        for name in ("content-type", "content-length", "content-security-policy", "etag"):
            assert head.headers.get(name) == get.headers.get(name), (path, name)
