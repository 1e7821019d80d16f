"""Agent bundles: a directory or a .zip holding agent.toml and its weights, read safely.

Every name is checked (no absolute paths, `..`, backslashes, drive letters, links, special files,
case-insensitive duplicates) and the file count, uncompressed size and compression ratio are
capped while the bytes are read, so a zip bomb stops within MAX_TOTAL_BYTES. The files land in
memory as {posix path: bytes}; nothing from a bundle is ever executed or unpickled. The kind's
handler (`agents.kind_registry`) checks the weights and builds the Team; `smoke_test` plays it
briefly. This module imports every kind's module, which registers the kind's handler, so that
any bundle it is given finds its kind.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import os
import re
import stat
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

import agents.kinds  # noqa: F401  (registers mlp, onnx and scripted)
import agents.phrl.bundle  # noqa: F401  (registers phrl)
from agents.base import StillTeam, Team, TeamObservation, observe_team
from agents.kind_registry import get_handler
from agents.manifest import (
    MANIFEST_NAME,
    ArchiveError,
    BundleError,
    Manifest,
    ManifestError,
    SmokeTestError,
    parse_manifest,
)
from arena.config import ArenaConfig
from arena.match import Match
from arena.observe import ACTION_SHAPE
from arena.state import Side

MAX_FILES = 64  # files in a bundle (zip directory entries and directories not counted)
MAX_DIRS = 64  # directories in a directory bundle, directory entries in a zip
MAX_DEPTH = 16  # path components in a name
MAX_TOTAL_BYTES = 64 * 1024 * 1024  # uncompressed bytes, all files together
MAX_RATIO = 100  # uncompressed / compressed, per zip member and overall...
RATIO_MIN_BYTES = 64 * 1024  # ...once more than this many bytes came out (tiny files vary)
ZIP_SLACK_BYTES = 1024 * 1024  # headers and central directory beyond the members' data
SMOKE_STEPS = 50
HASH_DOMAIN = b"vsss-bundle-v1\0"  # versions the canonical encoding content_hash uses

_CHUNK = 64 * 1024
_DRIVE = re.compile(r"^[A-Za-z]:")
# zipfile bounds its output per read() only for deflate; bzip2 and lzma decompress a whole
# input block at once, which a bomb can turn into gigabytes before any check runs
_ZIP_METHODS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
_OTHER: dict[Side, Side] = {"blue": "yellow", "yellow": "blue"}
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
_ZIP_MODE = (stat.S_IFREG | 0o644) << 16


@dataclasses.dataclass(frozen=True, slots=True)
class Bundle:
    """A bundle that passed the archive, manifest and kind checks: its parsed agent.toml, its
    files (read-only {relative posix path: bytes}), `content_hash(files)` and where it was read."""

    manifest: Manifest
    files: Mapping[str, bytes]
    sha256: str
    source: Path


def content_hash(files: Mapping[str, bytes]) -> str:
    """The sha256 hex digest of a bundle's canonical contents.

    Each (path, content) pair, in sorted path order, is encoded as the path in UTF-8, a NUL
    (never part of a checked name), the content's length as 8 big-endian bytes and the content,
    so the hash depends only on the files, not on whether they came from a directory or a zip.
    """
    digest = hashlib.sha256(HASH_DOMAIN)
    for path in sorted(files):
        content = files[path]
        digest.update(path.encode("utf-8") + b"\0" + len(content).to_bytes(8, "big"))
        digest.update(content)
    return digest.hexdigest()


def read_bundle_files(path: str | os.PathLike[str]) -> dict[str, bytes]:
    """Read a bundle directory or .zip safely into {relative posix path: bytes}.

    Raises:
        ArchiveError: The path is missing or not a directory or zip, the zip is corrupt or
            encrypted, or an entry breaks a rule (its message names the entry and the rule).
    """
    source = Path(path)
    if source.is_symlink():
        if source.is_dir():  # a linked file (a .zip) is only bytes; a linked tree is not ours
            raise ArchiveError(f"{source}: the bundle directory is a symlink; pass the target")
    elif not source.exists():
        raise ArchiveError(f"{source}: no such file or directory")
    try:
        if source.is_dir():
            return _read_dir(source)
        if not source.is_file():
            raise ArchiveError(f"{source}: not a bundle: expected a directory or a .zip file")
        if not zipfile.is_zipfile(source):
            if source.suffix.lower() == ".zip":
                raise ArchiveError(f"{source}: corrupt zip: not a readable zip archive")
            raise ArchiveError(f"{source}: not a bundle: expected a directory or a .zip file")
        return _read_zip(source, source, source.stat().st_size)
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as err:
        raise ArchiveError(f"{source}: corrupt zip: {type(err).__name__}: {err}") from None
    except OSError as err:
        raise ArchiveError(f"{source}: cannot read: {err}") from None


def read_bundle_data(data: bytes, label: str = "upload.zip") -> dict[str, bytes]:
    """Read a bundle .zip held in memory (an upload) as `read_bundle_files` reads a file;
    messages name it `label`, never a path on this machine.

    Raises:
        ArchiveError: Not a zip, a corrupt or encrypted one, or an entry that breaks a rule.
    """
    buf = io.BytesIO(data)
    try:
        if not zipfile.is_zipfile(buf):
            raise ArchiveError(f"{label}: not a bundle: expected a .zip file")
        return _read_zip(label, buf, len(data))
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError) as err:
        raise ArchiveError(f"{label}: corrupt zip: {type(err).__name__}: {err}") from None


def _reject(source: Path | str, name: str, rule: str) -> ArchiveError:
    return ArchiveError(f"{source}: entry {name!r}: {rule}")


def _too_large(source: Path | str, name: str) -> ArchiveError:
    return _reject(source, name, f"too large: the bundle exceeds {MAX_TOTAL_BYTES:,} bytes")


def _check_name(source: Path | str, name: str) -> None:
    """Raise unless `name` is a plain relative posix path inside the bundle."""
    if not name:
        raise _reject(source, name, "empty name")
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        raise _reject(source, name, "the name is not valid UTF-8") from None
    if "\0" in name or "\\" in name:
        raise _reject(source, name, "NUL or backslash in the name (use '/' between parts)")
    if name.startswith("/") or _DRIVE.match(name):
        raise _reject(source, name, "absolute path (names must be relative to the bundle)")
    parts = name.split("/")
    if ".." in parts:
        raise _reject(source, name, "'..' component (path traversal)")
    if "" in parts or "." in parts:
        raise _reject(source, name, "empty or '.' path component")
    if len(parts) > MAX_DEPTH:
        raise _reject(source, name, f"nested deeper than {MAX_DEPTH} levels")


def _add(source: Path | str, files: dict[str, bytes], folded: set[str], name: str) -> None:
    """Check that `name` may join `files` (count, duplicates); `folded` holds casefolded names."""
    if name in files or name.casefold() in folded:
        # a case-insensitive file system would unpack the two onto one file
        raise _reject(source, name, "duplicate name (names must differ ignoring case)")
    if len(files) >= MAX_FILES:
        raise _reject(source, name, f"too many files: the limit is {MAX_FILES}")
    folded.add(name.casefold())


def _read_dir(root: Path) -> dict[str, bytes]:
    """Every file under `root` (hidden ones too); any link or special file is an error."""
    files: dict[str, bytes] = {}
    folded: set[str] = set()
    total = dirs = 0
    stack: list[tuple[str, str]] = [(str(root), "")]
    while stack:
        directory, prefix = stack.pop()
        with os.scandir(directory) as it:
            entries = sorted(it, key=lambda e: e.name)
        for entry in entries:
            name = prefix + entry.name
            _check_name(root, name)
            if entry.is_symlink():
                raise _reject(root, name, "symlink (bundles may not hold links)")
            if entry.is_dir(follow_symlinks=False):
                dirs += 1
                if dirs > MAX_DIRS:
                    raise _reject(root, name, f"too many directories: the limit is {MAX_DIRS}")
                stack.append((entry.path, name + "/"))
            elif entry.is_file(follow_symlinks=False):
                _add(root, files, folded, name)
                files[name] = _read_regular(root, name, entry.path, MAX_TOTAL_BYTES - total)
                total += len(files[name])
            else:
                raise _reject(root, name, "special file (only regular files are allowed)")
    return files


def _read_regular(root: Path, name: str, path: str, budget: int) -> bytes:
    """A regular file's bytes, at most `budget` of them; no link is followed, no FIFO waited on."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):  # swapped in since the scan
            raise _reject(root, name, "special file (only regular files are allowed)")
        data = f.read(budget + 1)  # the file may grow after a stat: read, then check
    if len(data) > budget:
        raise _too_large(root, name)
    return data


def _read_zip(source: Path | str, zip_file: Path | io.BytesIO, size: int) -> dict[str, bytes]:
    """Every file member of the zip `zip_file` (`size` bytes; `source` names it in messages),
    checked before and while it is read."""
    if size > MAX_TOTAL_BYTES + ZIP_SLACK_BYTES:
        raise ArchiveError(f"{source}: the zip is larger than {MAX_TOTAL_BYTES:,} bytes")
    files: dict[str, bytes] = {}
    folded: set[str] = set()
    with zipfile.ZipFile(zip_file) as zf:
        members = [info for info in zf.infolist() if not _zip_entry_is_dir(source, info)]
        if len(members) > MAX_FILES:
            raise ArchiveError(f"{source}: too many files: {len(members)}; limit {MAX_FILES}")
        if len(zf.infolist()) - len(members) > MAX_DIRS:
            raise ArchiveError(f"{source}: more than {MAX_DIRS} directory entries")
        total = packed = 0
        for info in members:
            _add(source, files, folded, info.filename)
            files[info.filename] = _read_member(source, zf, info, MAX_TOTAL_BYTES - total)
            total += len(files[info.filename])
            packed += info.compress_size
            if total > RATIO_MIN_BYTES and total > MAX_RATIO * max(packed, 1):
                raise _reject(source, info.filename, f"compression ratio over {MAX_RATIO} overall")
    return files


def _zip_entry_is_dir(source: Path | str, info: zipfile.ZipInfo) -> bool:
    """Check a member's name and type; True for a directory entry (skipped)."""
    name = info.filename
    _check_name(source, name.removesuffix("/") if name.endswith("/") else name)
    mode = info.external_attr >> 16  # the unix st_mode, where a unix tool wrote one
    if stat.S_ISLNK(mode):
        raise _reject(source, name, "symlink (bundles may not hold links)")
    if name.endswith("/"):
        return True
    if stat.S_IFMT(mode) not in (0, stat.S_IFREG):
        raise _reject(source, name, "special file (only regular files are allowed)")
    if info.flag_bits & 0x1:
        raise _reject(source, name, "encrypted (bundles must not be password-protected)")
    if info.compress_type not in _ZIP_METHODS:
        raise _reject(source, name, f"compression method {info.compress_type}: use deflate")
    return False


def _read_member(
    source: Path | str, zf: zipfile.ZipFile, info: zipfile.ZipInfo, budget: int
) -> bytes:
    """A member's bytes, read in chunks and checked as they come: the header sizes may lie."""
    name, packed = info.filename, max(info.compress_size, 1)
    if info.file_size > RATIO_MIN_BYTES and info.file_size > MAX_RATIO * packed:
        raise _reject(source, name, f"compression ratio over {MAX_RATIO} (a zip bomb?)")
    chunks: list[bytes] = []
    size = 0
    with zf.open(info) as f:
        while chunk := f.read(_CHUNK):
            size += len(chunk)
            if size > budget:
                raise _too_large(source, name)
            if size > RATIO_MIN_BYTES and size > MAX_RATIO * packed:
                raise _reject(source, name, f"compression ratio over {MAX_RATIO} (a zip bomb?)")
            chunks.append(chunk)
    return b"".join(chunks)


def load_bundle(path: str | os.PathLike[str]) -> Bundle:
    """Read a bundle safely, parse agent.toml and run the kind's checks.

    Raises:
        ArchiveError, ManifestError, WeightsError, OnnxModelError, UnsupportedKindError.
    """
    return _bundle(read_bundle_files(path), str(path), Path(path).absolute(), check=True)


def load_bundle_data(data: bytes, *, label: str = "upload.zip", check: bool = True) -> Bundle:
    """A bundle .zip held in memory, read and checked as `load_bundle` does; its `source` is
    Path(label). With `check` False the kind's checks are skipped (the archive and the
    manifest are still checked): for bytes that `agents.sandbox` has already validated, which
    must not run a model in this process."""
    return _bundle(read_bundle_data(data, label), label, Path(label), check=check)


def _bundle(files: dict[str, bytes], label: str, source: Path, *, check: bool) -> Bundle:
    if MANIFEST_NAME not in files:
        nested = sorted(n for n in files if n.endswith("/" + MANIFEST_NAME))
        hint = f" (found {nested[0]}: pack the folder's contents, not the folder)" if nested else ""
        raise ManifestError(f"{label}: no {MANIFEST_NAME} at the top of the bundle{hint}")
    manifest = parse_manifest(files[MANIFEST_NAME])
    view = MappingProxyType(files)
    if check:
        with _crafted_data_refused(manifest.kind):
            get_handler(manifest.kind).check(manifest, view)
    return Bundle(manifest, view, content_hash(files), source)


@contextlib.contextmanager
def _crafted_data_refused(kind: str) -> Iterator[None]:
    """A parser driven past Python's recursion limit or a number past a float's range, in a
    kind's checks, refused as a BundleError: real weights are flat tables of small numbers,
    so only crafted data gets there, and it must not become a server error."""
    try:
        yield
    except (RecursionError, OverflowError) as err:
        raise BundleError(
            f"the {kind} bundle's data cannot be checked: {type(err).__name__} ({err}): "
            "something in it nests too deeply or holds a number too large"
        ) from None


def build_team(bundle: Bundle) -> Team:
    """The bundle's Team, named after its manifest."""
    manifest = bundle.manifest
    with _crafted_data_refused(manifest.kind):
        team = get_handler(manifest.kind).build(manifest, bundle.files)
    if not isinstance(team, Team):
        raise BundleError(f"the {manifest.kind} handler built {type(team).__name__}, not a Team")
    # only our own built-in code (kind "scripted") may read the world state; a network or
    # anything else a bundle supplies plays on the observations alone
    if getattr(team, "privileged", False) and manifest.kind != "scripted":
        raise BundleError(f"a {manifest.kind} bundle may not build a privileged team")
    try:
        team.name = manifest.name
    except (AttributeError, TypeError):  # slots or a read-only property: wrap instead
        team = _NamedTeam(team, manifest.name)
    return team


class _NamedTeam:
    """A Team under another name, for teams whose `name` cannot be set."""

    def __init__(self, team: Team, name: str) -> None:
        self._team = team
        self.name = name
        self.privileged = bool(getattr(team, "privileged", False))

    def reset(self, seed: int | None = None) -> None:
        self._team.reset(seed)

    def act(self, observation: TeamObservation) -> np.ndarray:
        return self._team.act(observation)

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        self._team.reset_batch(seeds)

    def act_batch(self, observations: Sequence[TeamObservation]) -> np.ndarray:
        return self._team.act_batch(observations)


def load_team(path: str | os.PathLike[str]) -> Team:
    """Load a bundle and build its Team (not smoke tested: see `validate_bundle`)."""
    return build_team(load_bundle(path))


def _problem(out: object, shape: tuple[int, ...]) -> str | None:
    """What is wrong with a team's output, or None."""
    if out is None:
        return "returned None"
    try:
        arr = np.asarray(out)
    except Exception as err:  # any failure to convert is the team's fault
        return f"returned something that is not an array ({type(err).__name__}: {err})"
    if arr.dtype.kind not in "iuf":
        return f"returned dtype {arr.dtype}, expected real numbers (float32)"
    if arr.shape != shape:
        return f"returned shape {arr.shape}, expected {shape}"
    bad = np.argwhere(~np.isfinite(arr))
    if len(bad):
        where = tuple(int(i) for i in bad[0])
        return f"returned a non-finite value ({arr[where]}) at index {where}"
    return None


def _call(what: str, fn: Callable[[], Any], shape: tuple[int, ...] | None = None) -> Any:
    """Run one team call; a raise or a bad output becomes a SmokeTestError naming `what`."""
    try:
        out = fn()
    except Exception as err:  # whatever the team raises fails the test
        raise SmokeTestError(f"smoke test, {what}: raised {type(err).__name__}: {err}") from err
    problem = None if shape is None else _problem(out, shape)
    if problem is not None:
        raise SmokeTestError(f"smoke test, {what}: {problem}")
    return out


def _play(team: Team, side: Side, steps: int, seed: int) -> None:
    """`steps` steps of a match mode game with `team` on `side` against StillTeam."""
    match, still = Match(ArenaConfig(mode="match")), StillTeam()
    privileged = bool(getattr(team, "privileged", False))  # as match play observes it
    _call(f"{side}, reset", lambda: team.reset(seed))
    result = match.reset(seed=seed)
    for step in range(steps):
        if result.done:
            break
        obs = observe_team(result, side, privileged=privileged)
        actions = np.asarray(
            _call(f"{side}, step {step}, act", lambda o=obs: team.act(o), ACTION_SHAPE)
        )
        other = still.act(observe_team(result, _OTHER[side], privileged=False))
        result = match.step(actions, other) if side == "blue" else match.step(other, actions)


def smoke_test(team: Team, *, steps: int = SMOKE_STEPS, seed: int = 0) -> None:
    """Play `team` briefly and check every output: (3, 2) real and finite.

    `steps` steps as blue, then a shorter run as yellow (the mirrored frame), each against
    StillTeam after `team.reset(seed)`; then `reset_batch([seed, seed + 1])` and `act_batch` on
    two matches' observations must give (2, 3, 2) finite actions.

    Raises:
        SmokeTestError: Naming the side, the step and what was wrong (or what was raised).
    """
    if steps < 1:
        raise ValueError(f"steps must be at least 1, got {steps}")
    _play(team, "blue", steps, seed)
    _play(team, "yellow", max(1, steps // 5), seed)
    seeds = [seed, seed + 1]
    _call("batch, reset_batch", lambda: team.reset_batch(seeds))
    privileged = bool(getattr(team, "privileged", False))
    results = [Match(ArenaConfig(mode="match")).reset(seed=s) for s in seeds]
    observations = [observe_team(r, "blue", privileged=privileged) for r in results]
    _call("batch, act_batch", lambda: team.act_batch(observations), (len(seeds), *ACTION_SHAPE))


def validate_bundle(path: str | os.PathLike[str]) -> Bundle:
    """Load a bundle, build its Team and smoke test it; returns the Bundle. This runs the
    model in this process, with no limits: for the operator's own files; an upload is
    validated by `agents.sandbox.validate_in_sandbox`."""
    bundle = load_bundle(path)
    smoke_test(build_team(bundle))
    return bundle


def validate_bundle_data(data: bytes, *, label: str = "upload.zip") -> Bundle:
    """`validate_bundle` for a .zip held in memory (what the sandbox runs)."""
    bundle = load_bundle_data(data, label=label)
    smoke_test(build_team(bundle))
    return bundle


def pack_bundle(src_dir: str | os.PathLike[str], out_zip: str | os.PathLike[str]) -> Bundle:
    """Validate a bundle directory and write it as a deterministic zip; returns the zip's Bundle.

    Members are sorted, dated 1980-01-01 00:00:00, mode 0o644 and deflated, so the same files
    always give the same bytes (and the directory's sha256). The zip is written to a temporary
    file and moved into place, so a failure never leaves a partial zip.

    Raises:
        ArchiveError: `src_dir` is not a directory, or `out_zip` is it or lies inside it.
        BundleError: Any failure of `validate_bundle`.
    """
    src, out = Path(src_dir), Path(out_zip)
    if not src.is_dir() or src.is_symlink():
        raise ArchiveError(f"{src}: not a bundle directory")
    src_real, out_real = src.resolve(), out.resolve()
    if out_real == src_real or src_real in out_real.parents:
        # the next pack would read the old zip as part of the bundle
        raise ArchiveError(f"{out}: refusing to write the zip inside the source directory {src}")
    if out.is_dir():
        raise ArchiveError(f"{out}: is a directory; name the .zip file to write")
    bundle = validate_bundle(src)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out_real.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            _write_zip(f, bundle.files)  # the validated bytes, not a second read of the dir
            f.flush()
            os.fsync(f.fileno())
        # read back before it takes the name: a directory can pass and its zip still fail
        # (a sparse file over the compression-ratio cap)
        packed = load_bundle(tmp)
        if packed.sha256 != bundle.sha256:  # a bug here, not in the bundle
            raise ArchiveError(f"{out}: the written zip does not match {src}")
        os.chmod(tmp, 0o644)
        os.replace(tmp, out_real)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return dataclasses.replace(packed, source=out.absolute())


def _write_zip(f: Any, files: Mapping[str, bytes]) -> None:
    with zipfile.ZipFile(f, "w") as zf:
        for name in sorted(files):
            info = zipfile.ZipInfo(name, date_time=_ZIP_TIME)
            info.external_attr = _ZIP_MODE
            info.create_system = 3  # unix, whatever this machine is, so the bytes never vary
            zf.writestr(info, files[name], compress_type=zipfile.ZIP_DEFLATED, compresslevel=9)
