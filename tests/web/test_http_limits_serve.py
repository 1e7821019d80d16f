"""The HTTP layer against a real `vsss serve`: a chunked 200 MB upload with no token is
answered 413 while it is still being sent, long before 10 MB have gone (uvicorn on a socket);
the pages and the API docs work in chromium under the Content-Security-Policy."""

from __future__ import annotations

import select
import socket
import time
from urllib.parse import urlsplit

import httpx2
import pytest
from serving import CHROMIUM, chromium_args, create_user, needs_chromium, serve

pytestmark = pytest.mark.slow  # starting `vsss serve` takes a few seconds

MB = 1024 * 1024
UPLOAD_LIMIT = 2 * MB
CHUNK = 64 * 1024


def chunked_upload_until_answered(url: str, *, total: int) -> tuple[bytes, int]:
    """POST /api/agents a multipart body of `total` bytes, chunked and without a token, and
    stop sending as soon as the server answers; (the answer's first bytes, bytes sent)."""
    parts = urlsplit(url)
    boundary = "vsss-boundary"
    head = (
        f"--{boundary}\r\n"
        'Content-Disposition: form-data; name="bundle"; filename="team.zip"\r\n'
        "Content-Type: application/zip\r\n\r\n"
    ).encode()
    request = (
        f"POST /api/agents HTTP/1.1\r\nHost: {parts.netloc}\r\n"
        f"Content-Type: multipart/form-data; boundary={boundary}\r\n"
        "Transfer-Encoding: chunked\r\n\r\n"
    ).encode()
    sent = 0
    answer = b""
    with socket.create_connection((parts.hostname, parts.port), timeout=30) as sock:
        # a small send buffer: what "sent" counts is close to what the server took
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, CHUNK)
        sock.sendall(request)
        pieces = [head] + [b"A" * CHUNK] * (total // CHUNK)
        deadline = time.monotonic() + 60
        for piece in pieces:
            readable, _, _ = select.select([sock], [], [], 0)
            if readable:
                break
            try:
                sock.sendall(b"%x\r\n%s\r\n" % (len(piece), piece))
            except (BrokenPipeError, ConnectionResetError):
                break
            sent += len(piece)
            assert time.monotonic() < deadline, f"still sending after {sent:,} bytes"
        # the server answered (or closed): read what it said
        sock.settimeout(10)
        try:
            while chunk := sock.recv(65536):
                answer += chunk
                if b"\r\n\r\n" in answer:
                    break
        except (ConnectionResetError, TimeoutError):
            pass
    return answer, sent


def test_a_chunked_200_mb_upload_without_a_token_is_refused_while_it_streams(tmp_path, monkeypatch):
    monkeypatch.setenv("VSSS_MAX_UPLOAD_BYTES", str(UPLOAD_LIMIT))
    with serve(tmp_path / "data", "--no-worker") as served:
        answer, sent = chunked_upload_until_answered(served.url, total=200 * MB)
        assert answer.startswith(b"HTTP/1.1 413 "), (answer, sent, served.log_text())
        assert sent < 10 * MB, sent
        # and the server goes on answering
        with socket.create_connection(("127.0.0.1", int(served.url.rsplit(":", 1)[1]))) as s:
            s.sendall(b"GET /api/agents HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n")
            assert s.recv(64).startswith(b"HTTP/1.1 200 ")
    assert not list((tmp_path / "data" / "bundles").glob(".upload-*"))


CHROMIUM_ARGS = chromium_args()
# third-party hosts the pages' own scripts try to reach, which the policy is meant to block
BLOCKED = ("cdn.redoc.ly", "api.github.com/repos/rerun-io", "tel.rerun.io")


@pytest.mark.browser
@needs_chromium
def test_the_pages_and_the_api_docs_work_under_the_content_security_policy(tmp_path):
    """Every page, the match page with its replay viewer and Swagger UI and ReDoc, in
    chromium: the policy blocks nothing they need (the console reports every violation)."""
    from playwright.sync_api import expect, sync_playwright

    data = tmp_path / "data"
    with serve(data, "--workers", "1", "--viewer") as served:
        token = create_user(data, "ada")
        auth = {"Authorization": f"Bearer {token}"}
        request = {"agents": ["scripted", "random"], "matches_per_pair": 1, "steps": 100}
        tid = httpx2.post(f"{served.url}/api/tournaments", json=request, headers=auth).json()["id"]
        deadline = time.monotonic() + 120
        while httpx2.get(f"{served.url}/api/tournaments/{tid}").json()["status"] != "finished":
            assert time.monotonic() < deadline, served.log_text()
            time.sleep(0.5)
        # the tournament's match (the ladder plays in the gaps too)
        query = {"tournament": tid}
        match_id = httpx2.get(f"{served.url}/api/matches", params=query).json()["items"][0]["id"]
        agents = httpx2.get(f"{served.url}/api/agents").json()
        agent_id = next(a["id"] for a in agents if a["name"] == "scripted")
        pages = {
            "/": "h1",
            "/leaderboard": "h1",
            "/agents": "form#upload-form",
            f"/agents/{agent_id}": "#kpi-trend svg",
            "/tournaments": "form#schedule-form",
            f"/tournaments/{tid}": "table#results",
            f"/matches/{match_id}": "iframe.replay-viewer",
            "/docs": ".swagger-ui .info .title",
            "/redoc": "redoc h1",
        }
        errors: list[str] = []  # the viewer's own requests abroad fail offline: not ours
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            page = browser.new_page()
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            for path, selector in pages.items():
                page.goto(f"{served.url}{path}")
                expect(page.locator(selector).first).to_be_visible(timeout=30_000)
                page.wait_for_load_state("networkidle")
                # blocked on purpose (no visitor's address goes to a third party), and the
                # pages work without them: ReDoc's "by Redocly" badge, an image from its CDN,
                # and the Rerun viewer's release check and usage report (sent while the page
                # is open, so whether they come within the visit depends on the machine's pace)
                csp = [e for e in errors if "Content Security Policy" in e]
                violations = [e for e in csp if not any(host in e for host in BLOCKED)]
                assert violations == [], (path, violations)
            browser.close()
