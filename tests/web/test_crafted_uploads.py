"""Crafted bundles over HTTP: each is a 422 that names the problem, never a 500, and no
message shows a path on the server; a model that loops, computes or allocates without end is
refused within the sandbox's limits while other clients are served; nothing of a refused or
half-done upload stays in the bundle directory."""

from __future__ import annotations

import gc
import io
import re
import struct
import threading
import time
import zipfile

import pytest
from hostile_models import alloc_model, busy_model, loop_model, onnx_bundle, zip_bytes

from league.settings import get_settings
from web.services import remove_orphaned_uploads

MEMORY_MIB, CPU_S = 1024, 3

BASE = 'name = "crafted"\nversion = "1.0.0"\nkind = "scripted"\n'
SCRIPTED = '[architecture]\nteam = "scripted"\n'


@pytest.fixture(autouse=True)
def sandbox_limits(monkeypatch):
    """Tighter limits than the defaults, so the hostile models hit them quickly (set before
    the `web` fixture reads the settings)."""
    monkeypatch.setenv("VSSS_SANDBOX_MEMORY_MIB", str(MEMORY_MIB))
    monkeypatch.setenv("VSSS_SANDBOX_CPU_S", str(CPU_S))
    get_settings.cache_clear()


def upload(web, data: bytes, token: str | None = None):
    files = {"bundle": ("crafted.zip", io.BytesIO(data), "application/zip")}
    return web.client.post("/api/agents", files=files, headers=web.auth(token or web.alice))


def manifest_zip(toml: str, **files: bytes) -> bytes:
    return zip_bytes({"agent.toml": toml.encode(), **files})


def assert_refused(web, response, fragment: str) -> str:
    assert response.status_code == 422, response.text
    detail = response.json()["detail"]
    assert fragment in detail
    # no path on the server: not the data directory, not a temporary upload file, not any
    # absolute path at all (a library's source file included)
    assert str(web.data_dir) not in detail and ".upload-" not in detail
    assert not re.search(r"(?<![\w.])/[\w.-]+/", detail), detail
    return detail


def nested_header_safetensors(depth: int = 400_000) -> bytes:
    header = b"[" * depth + b"]" * depth  # under the 1 MiB header limit
    return struct.pack("<Q", len(header)) + header


MLP = BASE.replace("scripted", "mlp") + 'author = "t"\n[architecture]\nhidden = [8]\n'

CRAFTED = {
    # what the issue found: each was a 500
    "deeply nested TOML": (
        manifest_zip(BASE + 'author = "t"\n[training]\nx = ' + "[" * 2000 + "]" * 2000),
        "nests arrays or inline tables too deeply",
    ),
    "a 400-digit number in a scripted team's parameters": (
        manifest_zip(
            BASE + 'author = "t"\n' + SCRIPTED + "[architecture.params]\n"
            f"switch_margin_m = {'9' * 400}\n"
        ),  # fmt: skip
        "a 400-digit integer is out of range",
    ),
    "a deeply nested safetensors header in a stored zip": (
        zip_bytes(
            {"agent.toml": MLP.encode(), "actor.safetensors": nested_header_safetensors()},
            method=zipfile.ZIP_STORED,
        ),  # fmt: skip
        "JSON header nests too deeply",
    ),
    # their relatives
    "dotted keys nested 5000 deep": (
        manifest_zip(BASE + 'author = "t"\n[training]\n' + "a." * 5000 + "b = 1\n"),
        "nest more than 8 levels deep",
    ),
    "nested inline tables": (
        manifest_zip(BASE + 'author = "t"\n[training]\nx = ' + "{a = " * 500 + "1" + "}" * 500),
        "too deeply",
    ),
    "a float out of range": (
        manifest_zip(
            BASE + 'author = "t"\n' + SCRIPTED + "[architecture.params]\nswitch_margin_m = 1e400\n"
        ),  # fmt: skip
        "inf is not allowed",
    ),
    "NaN in the training table": (
        manifest_zip(BASE + 'author = "t"\n' + SCRIPTED + "[training]\nlr = nan\n"),
        "training.lr: nan is not allowed",
    ),
    "a huge string": (
        manifest_zip(BASE + 'author = "t"\n' + SCRIPTED + f'[training]\nnote = "{"x" * 20_000}"\n'),
        "20,000 characters; the limit is 4,000",
    ),
    "a very long key": (
        manifest_zip(BASE + 'author = "t"\n' + SCRIPTED + f"[training]\n{'k' * 300} = 1\n"),
        "300 characters; the limit is 100",
    ),
    "not a zip": (b"PK\x03\x04 but not a zip at all" * 10, "upload.zip"),
    "path traversal": (zip_bytes({"agent.toml": b"", "../evil": b"x"}), "path traversal"),
}

# (top-level lines, [training] lines): each must be refused, naming the character
TEXT = {
    "a bidi override in the author": ('author = "ada\\u202egnp.exe"', ""),
    "a NUL in the description": ('author = "t"\ndescription = "a\\u0000b"', ""),
    "a zero-width space in the author": ('author = "a\\u200bda"', ""),
    "an escape sequence in the description": ('author = "t"\ndescription = "\\u001b[31m"', ""),
    "a bidi isolate in a training value": ('author = "t"', 'note = "x\\u2066y"'),
    "a control character in a training key": ('author = "t"', '"a\\u0007" = 1'),
}
CODEPOINT = re.compile(r"\\u([0-9a-f]{4})")


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_a_crafted_bundle_is_a_422_that_names_the_problem(web, case):
    data, fragment = CRAFTED[case]
    assert_refused(web, upload(web, data), fragment)
    assert not any(web.data_dir.joinpath("bundles").glob("*"))  # nothing kept


@pytest.mark.parametrize("case", sorted(TEXT))
def test_control_and_bidi_characters_are_refused_in_manifest_text(web, case):
    top, training = TEXT[case]
    toml = BASE + top + "\n" + SCRIPTED + (f"[training]\n{training}\n" if training else "")
    fragment = "U+" + CODEPOINT.search(top + training).group(1).upper()
    detail = assert_refused(web, upload(web, manifest_zip(toml)), fragment)
    assert "is not allowed" in detail


def test_plain_text_with_newlines_in_the_description_is_accepted(web):
    toml = BASE + 'author = "Ada Lovelace"\ndescription = """two\n\tlines, é ü 日本"""\n' + SCRIPTED
    response = upload(web, manifest_zip(toml))
    assert response.status_code == 201, response.text


def test_a_rejected_upload_names_the_upload_not_a_server_path(web):
    detail = assert_refused(web, upload(web, zip_bytes({"x/agent.toml": b""})), "upload.zip")
    assert detail.startswith("the bundle was rejected: upload.zip: no agent.toml")


@pytest.mark.parametrize(
    ("model", "fragment"),
    [
        pytest.param(loop_model, "a Loop node is control flow", id="loop-2^62"),
        pytest.param(lambda: alloc_model(4), f"more than {MEMORY_MIB} MiB", id="4-GiB-per-call"),
        pytest.param(
            busy_model, f"more than {CPU_S} s of CPU", id="cpu-bound", marks=pytest.mark.slow
        ),
    ],
)
def test_a_hostile_model_is_refused_while_other_clients_are_served(web, model, fragment):
    data = onnx_bundle(model())
    box: dict = {}
    worker = threading.Thread(target=lambda: box.update(response=upload(web, data)), daemon=True)
    bundle_dir = web.data_dir / "bundles"
    latencies, leftovers = [], set()
    # the objects the test session has made so far leave the collector's generations, so that
    # what is timed is the server while it validates, not a full collection of the whole
    # suite's heap: a GET once took 2.8 s in a full run (never with the module alone), and
    # such a collection is the likeliest pause of that length in a process this size
    gc.freeze()
    try:
        worker.start()
        while worker.is_alive() and len(latencies) < 10_000:
            started = time.monotonic()
            assert web.client.get("/api/agents").status_code == 200
            latencies.append(time.monotonic() - started)
            leftovers |= (
                {p.name for p in bundle_dir.glob(".upload-*")} if bundle_dir.is_dir() else set()
            )
            time.sleep(0.05)
    finally:
        gc.unfreeze()
    worker.join(get_settings().sandbox_wall_s + 30)
    assert not worker.is_alive(), "the upload did not finish within the sandbox's wall limit"
    assert_refused(web, box["response"], fragment)
    assert latencies and max(latencies) < 1.0, max(latencies)
    assert not leftovers  # nothing was written while the bundle was being validated


def test_remove_orphaned_uploads_deletes_only_leftover_upload_files(web, bundle_zip):
    kept = upload(web, bundle_zip().read_bytes())
    assert kept.status_code == 201
    bundle_dir = web.data_dir / "bundles"
    stored = sorted(p.name for p in bundle_dir.iterdir())
    assert len(stored) == 1 and not stored[0].startswith(".")  # the upload left nothing else
    for name in (".upload-abc123.zip", ".upload-killed"):
        (bundle_dir / name).write_bytes(b"half an upload")
    assert remove_orphaned_uploads(get_settings()) == 2
    assert sorted(p.name for p in bundle_dir.iterdir()) == stored
    assert remove_orphaned_uploads(get_settings()) == 0
    assert web.client.get(f"/api/agents/{kept.json()['id']}").status_code == 200


def test_the_app_removes_old_orphaned_uploads_when_it_starts(web):
    import os

    from fastapi.testclient import TestClient

    from web.app import ORPHANED_UPLOAD_AGE_S, create_app

    bundle_dir = web.data_dir / "bundles"
    bundle_dir.mkdir(parents=True, exist_ok=True)
    old, fresh = bundle_dir / ".upload-old.zip", bundle_dir / ".upload-fresh.zip"
    for path in (old, fresh):
        path.write_bytes(b"half an upload")
    stamp = time.time() - ORPHANED_UPLOAD_AGE_S - 60
    os.utime(old, (stamp, stamp))
    with TestClient(create_app()):  # its start-up runs here
        pass
    # a fresh one may be another server process's upload in flight: left for the next start
    assert not old.exists() and fresh.exists()
