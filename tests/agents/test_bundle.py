"""Bundles: safe reading (a hostile corpus generated here), content hash, load, smoke test, pack."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from agents import bundle
from agents.base import BaseTeam, StillTeam, TeamObservation
from agents.bundle import (
    content_hash,
    load_bundle,
    load_team,
    pack_bundle,
    read_bundle_files,
    smoke_test,
    validate_bundle,
)
from agents.manifest import ArchiveError, BundleError, ManifestError, SmokeTestError

SCRIPTED_TOML = b"""\
name = "scripted-test"
version = "1.0.0"
author = "tests"
kind = "scripted"

[architecture]
team = "still"
"""
SHIPPED = Path(__file__).resolve().parents[2] / "agents" / "bundles" / "scripted-v1"


def make_dir(root: Path, files: dict[str, bytes]) -> Path:
    for name, data in files.items():
        path = root / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return root


def make_zip(
    path: Path,
    members: list[tuple[str | zipfile.ZipInfo, bytes]],
    method: int = zipfile.ZIP_DEFLATED,
) -> Path:
    with warnings.catch_warnings():  # zipfile warns about the duplicates we write on purpose
        warnings.simplefilter("ignore")
        with zipfile.ZipFile(path, "w", compression=method) as zf:
            for name, data in members:
                zf.writestr(name, data)
    return path


def scripted_zip(path: Path, *extra: tuple[str | zipfile.ZipInfo, bytes]) -> Path:
    return make_zip(path, [("agent.toml", SCRIPTED_TOML), *extra])


@pytest.fixture
def scripted_dir(tmp_path: Path) -> Path:
    return make_dir(tmp_path / "team", {"agent.toml": SCRIPTED_TOML, "notes/readme.md": b"hi"})


def reject(path: Path, error: type[BundleError], fragment: str) -> None:
    with pytest.raises(error) as info:
        load_bundle(path)
    assert fragment in str(info.value), str(info.value)


# --- hostile corpus: names and types ---------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "fragment"),
    [
        ("../evil.txt", "'..' component"),
        ("weights/../../evil.txt", "'..' component"),
        ("/etc/passwd", "absolute path"),
        ("C:/evil.txt", "absolute path"),
        ("weights\\evil.txt", "backslash"),
        ("a//b.txt", "empty or '.' path component"),
        ("./a.txt", "empty or '.' path component"),
    ],
)
def test_zip_rejects_unsafe_names(tmp_path: Path, name: str, fragment: str) -> None:
    path = scripted_zip(tmp_path / "bad.zip", (name, b"x"))
    reject(path, ArchiveError, fragment)
    reject(path, ArchiveError, repr(name))  # the message names the entry


def test_zip_rejects_symlink_member(tmp_path: Path) -> None:
    link = zipfile.ZipInfo("link")
    link.external_attr = 0o120777 << 16
    reject(scripted_zip(tmp_path / "l.zip", (link, b"/etc/passwd")), ArchiveError, "symlink")


def test_zip_rejects_special_and_encrypted_members(tmp_path: Path) -> None:
    fifo = zipfile.ZipInfo("fifo")
    fifo.external_attr = (stat.S_IFIFO | 0o644) << 16
    reject(scripted_zip(tmp_path / "f.zip", (fifo, b"")), ArchiveError, "special file")
    path = scripted_zip(tmp_path / "e.zip", ("secret.bin", b"x"))
    data = bytearray(path.read_bytes())  # zipfile will not write the flag: set it by hand
    entry = data.rindex(b"PK\x01\x02")  # the central directory entry of the last member
    data[entry + 8] |= 0x1  # general purpose flag bit 0: encrypted
    path.write_bytes(bytes(data))
    reject(path, ArchiveError, "'secret.bin': encrypted")


def test_zip_rejects_other_compression_methods(tmp_path: Path) -> None:
    path = make_zip(tmp_path / "b.zip", [("agent.toml", SCRIPTED_TOML)], zipfile.ZIP_BZIP2)
    reject(path, ArchiveError, "compression method 12")


def test_dir_rejects_symlinks(tmp_path: Path, scripted_dir: Path) -> None:
    (scripted_dir / "notes" / "link").symlink_to("/etc/passwd")
    reject(scripted_dir, ArchiveError, "'notes/link': symlink")
    (scripted_dir / "notes" / "link").unlink()
    (scripted_dir / "loop").symlink_to(scripted_dir)  # a linked directory too
    reject(scripted_dir, ArchiveError, "'loop': symlink")
    (scripted_dir / "loop").unlink()
    (tmp_path / "alias").symlink_to(scripted_dir)  # the bundle directory itself
    reject(tmp_path / "alias", ArchiveError, "is a symlink")


def test_dir_rejects_special_files(scripted_dir: Path) -> None:
    os.mkfifo(scripted_dir / "pipe")
    reject(scripted_dir, ArchiveError, "'pipe': special file")


def test_dir_rejects_backslash_names(scripted_dir: Path) -> None:
    (scripted_dir / "a\\b").write_bytes(b"x")
    reject(scripted_dir, ArchiveError, "backslash")


def test_case_insensitive_duplicates(tmp_path: Path) -> None:
    path = scripted_zip(tmp_path / "d.zip", ("Actor.bin", b"1"), ("actor.bin", b"2"))
    reject(path, ArchiveError, "'actor.bin': duplicate name")
    path = scripted_zip(tmp_path / "e.zip", ("x.bin", b"1"), ("x.bin", b"2"))
    reject(path, ArchiveError, "'x.bin': duplicate name")
    root = make_dir(tmp_path / "dir", {"agent.toml": SCRIPTED_TOML, "W.bin": b"1", "w.bin": b"2"})
    reject(root, ArchiveError, "duplicate name")


# --- hostile corpus: sizes -------------------------------------------------------------------


def test_zip_bomb_is_stopped(tmp_path: Path) -> None:
    path = tmp_path / "bomb.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("agent.toml", SCRIPTED_TOML)
        with zf.open("zeros.bin", "w") as f:
            chunk = bytes(1 << 20)
            for _ in range(80):  # 80 MiB of zeros deflate to about 80 KiB
                f.write(chunk)
    assert path.stat().st_size < 1 << 20
    reject(path, ArchiveError, "'zeros.bin': compression ratio over 100")


def test_overall_compression_ratio(tmp_path: Path) -> None:
    members = [(f"part{i}.bin", bytes(60_000)) for i in range(20)]  # each under 64 KiB
    reject(scripted_zip(tmp_path / "parts.zip", *members), ArchiveError, "overall")


@pytest.mark.parametrize("form", ["zip", "dir"])
def test_too_many_files(tmp_path: Path, form: str) -> None:
    files = {f"f{i:02d}.txt": b"x" for i in range(bundle.MAX_FILES)}
    files["agent.toml"] = SCRIPTED_TOML
    if form == "zip":
        path = make_zip(tmp_path / "many.zip", list(files.items()))
    else:
        path = make_dir(tmp_path / "many", files)
    reject(path, ArchiveError, "too many files")


@pytest.mark.parametrize("form", ["zip", "dir"])
def test_total_size_cap(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, form: str) -> None:
    monkeypatch.setattr(bundle, "MAX_TOTAL_BYTES", 4096)
    # the cap is enforced on the bytes as they are read, member by member: each is small
    noise = np.random.default_rng(0).bytes(1500)  # incompressible: no ratio error
    files = {"agent.toml": SCRIPTED_TOML, "a.bin": noise, "b.bin": noise, "c.bin": noise}
    if form == "zip":
        path = make_zip(tmp_path / "big.zip", list(files.items()))
    else:
        path = make_dir(tmp_path / "big", files)
    reject(path, ArchiveError, "too large: the bundle exceeds 4,096 bytes")


def test_not_a_bundle(tmp_path: Path) -> None:
    plain = tmp_path / "team.zip"  # named a zip, and not one: a corrupt zip
    plain.write_bytes(b"just some text, not a zip")
    reject(plain, ArchiveError, "corrupt zip: not a readable zip archive")
    text = tmp_path / "team.txt"
    text.write_bytes(b"just some text")
    reject(text, ArchiveError, "not a bundle: expected a directory or a .zip file")
    reject(tmp_path / "missing.zip", ArchiveError, "no such file or directory")


def test_corrupt_zip(tmp_path: Path) -> None:
    path = make_zip(tmp_path / "c.zip", [("agent.toml", SCRIPTED_TOML)], zipfile.ZIP_STORED)
    data = bytearray(path.read_bytes())
    at = data.index(b"scripted-test")
    data[at : at + 8] = b"XXXXXXXX"  # the stored bytes no longer match their CRC
    path.write_bytes(bytes(data))
    reject(path, ArchiveError, "corrupt zip")


# --- hostile corpus: manifest ----------------------------------------------------------------


def test_oversized_manifest(tmp_path: Path) -> None:
    toml = SCRIPTED_TOML + b"# padding\n" * 7000  # 70 kB; a directory, so no ratio cap
    reject(make_dir(tmp_path / "t", {"agent.toml": toml}), ManifestError, "the limit is 65,536")


def test_manifest_not_toml(tmp_path: Path) -> None:
    path = make_zip(tmp_path / "x.zip", [("agent.toml", b"name = [unclosed\n")])
    reject(path, ManifestError, "not valid UTF-8 TOML")


def test_missing_manifest(tmp_path: Path) -> None:
    reject(make_zip(tmp_path / "m.zip", [("actor.bin", b"x")]), ManifestError, "no agent.toml")
    nested = make_zip(tmp_path / "n.zip", [("team/agent.toml", SCRIPTED_TOML)])
    reject(nested, ManifestError, "found team/agent.toml")


@pytest.mark.parametrize(
    ("old", "new", "fragment"),
    [
        (b'kind = "scripted"', b'kind = "lisp"', "kind"),
        (b'name = "scripted-test"', b'name = "Bad Name!"', "name"),
    ],
)
def test_manifest_schema(tmp_path: Path, old: bytes, new: bytes, fragment: str) -> None:
    toml = SCRIPTED_TOML.replace(old, new)
    with pytest.raises(ManifestError, match="does not match the schema") as info:
        load_bundle(make_zip(tmp_path / "s.zip", [("agent.toml", toml)]))
    assert fragment in str(info.value)


def test_unknown_builtin_team(tmp_path: Path) -> None:
    toml = SCRIPTED_TOML.replace(b'team = "still"', b'team = "nobody"')
    reject(make_zip(tmp_path / "u.zip", [("agent.toml", toml)]), ManifestError, "'nobody'")


# --- content hash and loading ----------------------------------------------------------------


def test_content_hash_is_canonical() -> None:
    files = {"a": b"1", "b/c": b"22"}
    assert content_hash(files) == content_hash(dict(reversed(files.items())))
    assert content_hash(files) != content_hash({"a": b"1", "b/c": b"23"})
    assert content_hash({"a": b"bc"}) != content_hash({"ab": b"c"})  # no ambiguous boundary
    assert len(content_hash({})) == 64


def test_dir_and_zip_have_the_same_identity(tmp_path: Path, scripted_dir: Path) -> None:
    other = make_zip(  # another tool's zip: other order, timestamps and a directory entry
        tmp_path / "other.zip",
        [("notes/", b""), ("notes/readme.md", b"hi"), ("agent.toml", SCRIPTED_TOML)],
    )
    from_dir, from_zip = load_bundle(scripted_dir), load_bundle(other)
    assert from_dir.sha256 == from_zip.sha256
    assert dict(from_dir.files) == {"agent.toml": SCRIPTED_TOML, "notes/readme.md": b"hi"}
    assert from_zip.manifest.name == "scripted-test"
    assert from_zip.source == other.absolute()
    with pytest.raises(TypeError):
        from_dir.files["agent.toml"] = b""  # type: ignore[index]


def test_hidden_files_count(tmp_path: Path, scripted_dir: Path) -> None:
    before = load_bundle(scripted_dir).sha256
    (scripted_dir / ".hidden").write_bytes(b"x")
    assert ".hidden" in read_bundle_files(scripted_dir)
    assert load_bundle(scripted_dir).sha256 != before


def test_load_team_names_the_team(scripted_dir: Path) -> None:
    team = load_team(scripted_dir)
    assert team.name == "scripted-test"
    assert team.privileged is False


def test_the_loader_registers_every_kind_it_may_be_given() -> None:
    # a fresh interpreter: in this one, other test modules may have imported the kinds already
    code = (
        "from agents.bundle import load_bundle\n"
        "from agents.kind_registry import registered_kinds\n"
        "from agents.manifest import KINDS\n"
        "from agents.registry import SHIPPED_DIR\n"
        "assert registered_kinds() == tuple(sorted(KINDS)), registered_kinds()\n"
        "assert load_bundle(SHIPPED_DIR / 'phrl-v1').manifest.kind == 'phrl'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


# --- fake kinds: what the bundle module does with a handler's team ---------------------------


@pytest.fixture
def build_with(monkeypatch: pytest.MonkeyPatch) -> Callable[[Callable[[], object]], None]:
    def install(factory: Callable[[], object]) -> None:
        class Handler:
            kind = "scripted"

            def check(self, manifest: object, files: object) -> None:
                pass

            def build(self, manifest: object, files: object) -> object:
                return factory()

        monkeypatch.setattr(bundle, "get_handler", lambda kind: Handler())

    return install


class FixedNameTeam(StillTeam):
    @property
    def name(self) -> str:  # type: ignore[override]
        return "fixed"


class PrivilegedTeam(StillTeam):
    privileged = True


def test_unsettable_name_is_wrapped(scripted_dir: Path, build_with: Callable) -> None:
    build_with(FixedNameTeam)
    team = load_team(scripted_dir)
    assert team.name == "scripted-test"
    smoke_test(team, steps=5)


def test_only_scripted_bundles_may_be_privileged(tmp_path: Path, build_with: Callable) -> None:
    build_with(PrivilegedTeam)
    assert load_team(make_dir(tmp_path / "s", {"agent.toml": SCRIPTED_TOML})).privileged
    onnx = SCRIPTED_TOML.replace(b'kind = "scripted"', b'kind = "onnx"')
    with pytest.raises(BundleError, match="may not build a privileged team"):
        load_team(make_dir(tmp_path / "o", {"agent.toml": onnx}))


def test_not_a_team(scripted_dir: Path, build_with: Callable) -> None:
    build_with(object)
    with pytest.raises(BundleError, match="built object, not a Team"):
        load_team(scripted_dir)


# --- smoke test ------------------------------------------------------------------------------


class NanTeam(BaseTeam):
    def __init__(self, side: str = "blue", at_step: int = 3) -> None:
        self.side, self.at_step = side, at_step

    def act(self, observation: TeamObservation) -> np.ndarray:
        out = np.zeros((3, 2), dtype=np.float32)
        if observation.side == self.side and observation.step >= self.at_step:
            out[1, 0] = np.nan
        return out


class WrongShapeTeam(BaseTeam):
    def act(self, observation: TeamObservation) -> np.ndarray:
        return np.zeros((2, 2), dtype=np.float32)


class RaisingTeam(BaseTeam):
    def act(self, observation: TeamObservation) -> np.ndarray:
        raise RuntimeError("boom")


class TextTeam(BaseTeam):
    def act(self, observation: TeamObservation) -> list[list[str]]:
        return [["a", "b"]] * 3


class BadBatchTeam(StillTeam):
    def act_batch(self, observations: object) -> np.ndarray:
        return np.full((2, 3, 2), np.inf, dtype=np.float32)


@pytest.mark.parametrize(
    ("team", "fragments"),
    [
        (NanTeam(), ["blue, step 3, act", "non-finite value (nan) at index (1, 0)"]),
        (NanTeam("yellow", 0), ["yellow, step 0", "non-finite"]),
        (WrongShapeTeam(), ["blue, step 0", "shape (2, 2), expected (3, 2)"]),
        (RaisingTeam(), ["blue, step 0", "raised RuntimeError: boom"]),
        (TextTeam(), ["blue, step 0", "expected real numbers"]),
        (BadBatchTeam(), ["act_batch", "non-finite value (inf)"]),
    ],
)
def test_smoke_test_failures(team: BaseTeam, fragments: list[str]) -> None:
    with pytest.raises(SmokeTestError) as info:
        smoke_test(team)
    for fragment in fragments:
        assert fragment in str(info.value), str(info.value)


def test_smoke_test_passes_good_teams() -> None:
    smoke_test(StillTeam())
    smoke_test(StillTeam(), steps=3, seed=5)
    with pytest.raises(ValueError, match="at least 1"):
        smoke_test(StillTeam(), steps=0)


def test_validate_bundle_runs_the_smoke_test(scripted_dir: Path, build_with: Callable) -> None:
    assert validate_bundle(scripted_dir).manifest.name == "scripted-test"
    build_with(NanTeam)
    load_bundle(scripted_dir)  # the kind's checks alone pass...
    with pytest.raises(SmokeTestError, match="non-finite"):
        validate_bundle(scripted_dir)  # ...the arena run does not


def test_shipped_scripted_bundle_validates() -> None:
    assert validate_bundle(SHIPPED).manifest.name == "scripted-v1"


# --- pack ------------------------------------------------------------------------------------


def test_pack_is_deterministic(tmp_path: Path, scripted_dir: Path) -> None:
    first = pack_bundle(scripted_dir, tmp_path / "one.zip")
    os.utime(scripted_dir / "agent.toml", (1_000_000, 1_000_000))  # mtimes do not matter
    (scripted_dir / "notes" / "readme.md").chmod(0o600)  # nor permissions
    second = pack_bundle(scripted_dir, tmp_path / "two.zip")
    assert (tmp_path / "one.zip").read_bytes() == (tmp_path / "two.zip").read_bytes()
    assert first.sha256 == second.sha256 == load_bundle(scripted_dir).sha256
    assert first.source == (tmp_path / "one.zip").absolute()
    with zipfile.ZipFile(tmp_path / "one.zip") as zf:
        infos = zf.infolist()
    assert [i.filename for i in infos] == ["agent.toml", "notes/readme.md"]
    for info in infos:
        assert info.date_time == (1980, 1, 1, 0, 0, 0)
        assert info.external_attr >> 16 == stat.S_IFREG | 0o644
        assert info.compress_type == zipfile.ZIP_DEFLATED


def test_pack_overwrites_atomically(tmp_path: Path, scripted_dir: Path) -> None:
    out = tmp_path / "team.zip"
    out.write_bytes(b"old")
    pack_bundle(scripted_dir, out)
    assert load_bundle(out).sha256 == load_bundle(scripted_dir).sha256
    (scripted_dir / "agent.toml").write_bytes(b"not = [toml")
    good = out.read_bytes()
    with pytest.raises(ManifestError):
        pack_bundle(scripted_dir, out)
    assert out.read_bytes() == good  # a failed pack leaves the old zip alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["team", "team.zip"]  # no temp file


def test_pack_refuses_to_write_into_the_source(tmp_path: Path, scripted_dir: Path) -> None:
    for out in (scripted_dir / "team.zip", scripted_dir / "notes" / "t.zip", scripted_dir):
        with pytest.raises(ArchiveError, match="inside the source directory"):
            pack_bundle(scripted_dir, out)
    assert not (scripted_dir / "team.zip").exists()
    with pytest.raises(ArchiveError, match="not a bundle directory"):
        pack_bundle(scripted_zip(tmp_path / "z.zip"), tmp_path / "out.zip")


def test_pack_checks_the_zip_before_it_takes_the_name(tmp_path: Path) -> None:
    # a directory has no compression ratio; its zip does, and must not be left behind
    root = make_dir(tmp_path / "sparse", {"agent.toml": SCRIPTED_TOML, "zeros.bin": bytes(1 << 20)})
    load_bundle(root)
    with pytest.raises(ArchiveError, match="compression ratio"):
        pack_bundle(root, tmp_path / "sparse.zip")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sparse"]
