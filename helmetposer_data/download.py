"""Download the HelmetPoser bags from the official Google Drive folder, a mirror or local files.

Every bag lands in ``ROOT/raw/A_w.bag`` (see :func:`raw_bag_path`) only after it was written
completely to ``A_w.bag.part`` and checked: the ROS1 magic ``#ROSBAG V2.0``, the size and the
sha256 listed in the package manifest (``manifest.json`` shipped with the package). Where the
manifest does not know a hash yet, the first download records it in ``ROOT/raw/.hashes.json``
and every later check compares against that record. A file that fails a check is moved aside
to ``A_w.bag.bad-<timestamp>`` and never used.

Three sources:

* the official Google Drive folder (default), through ``gdown``;
* an HTTP(S) mirror (``mirror=`` or env ``HELMETPOSER_MIRROR``): a base URL serving ``A_w.bag``
  etc. and optionally a ``manifest.json``; downloads resume with ``Range`` and retry with
  exponential backoff;
* a local folder (``from_dir=``) of bags or zip archives downloaded by hand in a browser.

A file lock per target keeps parallel processes (DDP ranks) from downloading the same bag twice.

Example:
    >>> from helmetposer_data.download import download  # doctest: +SKIP
    >>> summary = download("~/data/helmetposer", subjects="D")  # doctest: +SKIP
    >>> summary.raise_for_failures().paths["D_w"]  # doctest: +SKIP
    PosixPath('/home/me/data/helmetposer/raw/D_w.bag')

Command line: ``python -m helmetposer_data.download --help``.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import glob
import hashlib
import html
import inspect
import json
import os
import re
import shlex
import shutil
import stat
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path, PurePosixPath
from typing import Any, BinaryIO, Protocol
from urllib.parse import quote, urljoin, urlsplit

import filelock
import requests
from tqdm import tqdm

from helmetposer_data import registry

__all__ = [
    "BAG_MAGIC",
    "DRIVE_FOLDER_ID",
    "DRIVE_FOLDER_URL",
    "HTTP_SETTINGS",
    "DownloadError",
    "DownloadSummary",
    "FileResult",
    "HttpSettings",
    "default_root",
    "download",
    "inventory",
    "main",
    "match_sequence_id",
    "raw_bag_path",
    "verify",
]

#: Id of the official public Google Drive folder (linked from the HelmetPoser project page).
DRIVE_FOLDER_ID = "17zXelc3acoyY49U6o2rZdKZ3fnDUKN4L"
DRIVE_FOLDER_URL = f"https://drive.google.com/drive/folders/{DRIVE_FOLDER_ID}"
#: First bytes of every ROS1 bag.
BAG_MAGIC = b"#ROSBAG V2.0\n"

_CHUNK_BYTES = 1 << 20
# urllib3 drops the bytes of a read that a closed connection cuts short, so read the network
# in small pieces: an interrupted transfer then keeps all but the last piece for resuming.
_NET_CHUNK_BYTES = 64 * 1024
_HEAD_BYTES = 64 * 1024
_DISK_MARGIN_BYTES = 16 * 1024 * 1024
_USER_AGENT = "helmetposer-data (python-requests)"
_HASHES_NAME = ".hashes.json"
_LOCKS_DIR = ".locks"
_INCOMPLETE_SUFFIXES = (".part", ".crdownload", ".download", ".partial", ".tmp", ".opdownload")
_CLI = "python -m helmetposer_data.download"


def _cli(root: Path) -> str:
    """The download command for ``root``, so that a suggested fix acts on the same root."""
    return f"{_CLI} --root {shlex.quote(str(root))}"


class DownloadError(RuntimeError):
    """A bag could not be downloaded, imported or verified; the message says what to do."""


class _TransientError(DownloadError):
    """A failure worth retrying (5xx, dropped connection, timeout)."""


@dataclass(frozen=True)
class HttpSettings:
    """Network behaviour of mirror (and Drive) downloads.

    Attributes:
        connect_timeout_s: Seconds to wait for a connection.
        read_timeout_s: Seconds to wait for the server between bytes.
        retries: Consecutive failed attempts (without new bytes) tolerated per file.
        backoff_s: First retry delay; doubles after each failed attempt.
        max_backoff_s: Upper bound of one retry delay.
    """

    connect_timeout_s: float = 15.0
    read_timeout_s: float = 60.0
    retries: int = 5
    backoff_s: float = 1.0
    max_backoff_s: float = 60.0


#: Module-wide network settings (replace with a new :class:`HttpSettings` to change them).
HTTP_SETTINGS = HttpSettings()


# --------------------------------------------------------------------------- results


@dataclass
class FileResult:
    """What happened to one sequence's bag.

    Attributes:
        sequence_id: Sequence id such as ``A_w``.
        status: ``done``, ``skipped`` or ``failed`` (download); ``verified``, ``failed``
            (verify); ``verified``, ``present``, ``partial`` or ``missing`` (inventory).
        path: Where the bag lives (or would live) under the root.
        size: Size on disk in bytes, when there is a file.
        sha256: Hex digest, when computed or known from a record.
        source: ``drive``, ``mirror``, ``from-dir`` or ``disk``.
        detail: Why: what was checked, or what went wrong and what to do.
    """

    sequence_id: str
    status: str
    path: Path
    size: int | None = None
    sha256: str | None = None
    source: str = ""
    detail: str = ""


@dataclass
class DownloadSummary:
    """Outcome of :func:`download`, :func:`verify` or :func:`inventory`.

    Attributes:
        root: The dataset root.
        results: One entry per selected sequence, in registry order.
        unmatched: Names seen in the source (listing, folder, archive) that match no sequence,
            or were rejected as unsafe, each with the reason.
        notes: Other things worth telling the user.
    """

    root: Path
    results: list[FileResult] = field(default_factory=list)
    unmatched: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def _with(self, *statuses: str) -> list[FileResult]:
        return [r for r in self.results if r.status in statuses]

    @property
    def done(self) -> list[FileResult]:
        """Files downloaded or imported in this call."""
        return self._with("done")

    @property
    def skipped(self) -> list[FileResult]:
        """Files already present and verified, left alone."""
        return self._with("skipped")

    @property
    def failed(self) -> list[FileResult]:
        """Files that could not be obtained or failed verification."""
        return self._with("failed")

    @property
    def ok(self) -> bool:
        """True when nothing failed."""
        return not self.failed

    @property
    def paths(self) -> dict[str, Path]:
        """Sequence id -> bag path for every sequence whose bag is usable."""
        return {r.sequence_id: r.path for r in self._with("done", "skipped", "verified")}

    def raise_for_failures(self) -> DownloadSummary:
        """Return ``self``, or raise if any file failed.

        Raises:
            DownloadError: Listing every failed sequence and why.
        """
        if self.failed:
            lines = [f"{len(self.failed)} of {len(self.results)} bag(s) failed under {self.root}:"]
            lines += [f"- {r.sequence_id}: {r.detail}" for r in self.failed]
            raise DownloadError("\n".join(lines))
        return self

    def format_table(self) -> str:
        """The summary as a text table, followed by failure details and unmatched names."""
        rows = [
            (r.sequence_id, r.status, _human_size(r.size), r.source, _first_line(r.detail))
            for r in self.results
        ]
        lines = [_table(("sequence", "status", "size", "source", "why"), rows)] if rows else []
        counts: dict[str, int] = {}
        for r in self.results:
            counts[r.status] = counts.get(r.status, 0) + 1
        tally = ", ".join(f"{n} {s}" for s, n in counts.items()) or "nothing selected"
        lines.append(f"{tally} (root: {self.root})")
        if self.failed:
            lines.append("Failures:")
            lines += [f"  {r.sequence_id}: {r.detail}" for r in self.failed]
        if self.unmatched:
            lines.append("Not used (match no sequence, or unsafe):")
            lines += [f"  {name}" for name in self.unmatched]
        lines += [f"Note: {note}" for note in self.notes]
        return "\n".join(lines)


def _first_line(text: str, width: int = 100) -> str:
    line = text.strip().splitlines()[0] if text.strip() else ""
    return line if len(line) <= width else line[: width - 3] + "..."


def _human_size(size: int | None) -> str:
    if size is None:
        return "-"
    value = float(size)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.0f} {unit}" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024
    return f"{value:.1f} GiB"  # pragma: no cover


def _table(headers: tuple[str, ...], rows: list[tuple[str, ...]]) -> str:
    widths = [max(len(str(c)) for c in col) for col in zip(headers, *rows, strict=True)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    return "\n".join(fmt.format(*row).rstrip() for row in (headers, *rows))


# --------------------------------------------------------------------------- paths


def default_root() -> Path:
    """Dataset root: env ``HELMETPOSER_ROOT``, else ``$XDG_CACHE_HOME/helmetposer``.

    ``$XDG_CACHE_HOME`` defaults to ``~/.cache``.
    """
    env = os.environ.get("HELMETPOSER_ROOT")
    if env:
        return Path(env).expanduser()
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache).expanduser() / "helmetposer"


def _resolve_root(root: str | os.PathLike[str] | None) -> Path:
    return (Path(root).expanduser() if root is not None else default_root()).absolute()


def raw_bag_path(root: str | os.PathLike[str] | None, sequence_id: str) -> Path:
    """Where the raw bag of a sequence lives: ``ROOT/raw/A_w.bag``.

    Args:
        root: Dataset root; ``None`` means :func:`default_root`.
        sequence_id: Any spelling :func:`registry.parse_sequence` accepts.

    Raises:
        RegistryError: Unknown sequence id.
    """
    seq = registry.parse_sequence(sequence_id)
    return _resolve_root(root) / "raw" / seq.filename


def _lock_path(root: str | os.PathLike[str] | None, sequence_id: str) -> Path:
    target = raw_bag_path(root, sequence_id)
    return target.parent / _LOCKS_DIR / f"{target.name}.lock"


def _bad_name(target: Path) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime())
    candidate = target.with_name(f"{target.name}.bad-{stamp}")
    n = 1
    while candidate.exists() or candidate.is_symlink():
        candidate = target.with_name(f"{target.name}.bad-{stamp}-{n}")
        n += 1
    return candidate


def _quarantine(path: Path, target: Path) -> Path:
    bad = _bad_name(target)
    os.replace(path, bad)
    return bad


def _discard(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        path.unlink()


def _fresh_part(part: Path, raw: Path) -> None:
    """Make sure ``part`` is a regular file of ours inside ``raw`` (or absent)."""
    if part.parent.resolve() != raw.resolve():
        raise DownloadError(f"refusing to write {part}: it is outside {raw}")
    if part.is_symlink() or (part.exists() and part.stat().st_nlink > 1):
        # Never write through a link: the bytes would land in someone else's file.
        part.unlink()


def _write_json_atomic(path: Path, data: Any) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=1, sort_keys=True)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        _discard(Path(tmp))
        raise


# --------------------------------------------------------------------------- name matching

_SUBJECT_LETTERS = {s.lower() for s in registry.SUBJECTS}
_MOTION_WORDS = registry.MOTION_ALIASES


def match_sequence_id(name: str) -> str | None:
    """Match a file name to a sequence id, tolerantly; ``None`` if none or ambiguous.

    Accepts ``A_w.bag``, ``a_w.bag``, ``A-walk.bag``, ``A_walking.bag``, ``Aw.bag``,
    ``A_w (1).bag`` (browser duplicate), ``A_w.zip``, ``A_w.bag.zip``, ``subject_A_run.bag``
    and any directory prefix. A name that would match two sequences matches none.

    Example:
        >>> match_sequence_id("HelmetPoser/d-Stairs.bag")
        'D_c'
    """
    stem = PurePosixPath(name.replace("\\", "/")).name.lower()
    while True:
        trimmed = re.sub(r"\.(bag|zip)$", "", stem)
        if trimmed == stem:
            break
        stem = trimmed
    stem = re.sub(r"\s*\(\d+\)$", "", stem)
    tokens = [t for t in re.split(r"[^a-z0-9]+", stem) if t]
    found: set[str] = set()
    for i, tok in enumerate(tokens):
        if tok in _SUBJECT_LETTERS and i + 1 < len(tokens) and tokens[i + 1] in _MOTION_WORDS:
            found.add(f"{tok.upper()}_{_MOTION_WORDS[tokens[i + 1]]}")
        elif len(tok) > 1 and tok[0] in _SUBJECT_LETTERS and tok[1:] in _MOTION_WORDS:
            found.add(f"{tok[0].upper()}_{_MOTION_WORDS[tok[1:]]}")
    return found.pop() if len(found) == 1 else None


def _unsafe_name(name: str) -> str | None:
    """Why a name from a listing, manifest or archive may not be used as a path, or None."""
    if not name or "\x00" in name:
        return "empty name"
    if name.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", name):
        return "absolute path"
    if ".." in re.split(r"[/\\]", name):
        return "path traversal ('..')"
    return None


# --------------------------------------------------------------------------- manifests


@dataclass(frozen=True)
class _Entry:
    name: str
    size: int | None
    sha256: str | None


def _parse_entries(data: Any, origin: str) -> dict[str, _Entry]:
    """Parse the ``files`` of a manifest into sequence id -> entry."""
    files = data.get("files") if isinstance(data, dict) else data
    if not isinstance(files, list):
        raise DownloadError(
            f"{origin}: expected a JSON list of files or an object with a 'files' list "
            "of {name, size, sha256}; fix the manifest or remove it"
        )
    entries: dict[str, _Entry] = {}
    for item in files:
        name = item.get("name") if isinstance(item, dict) else None
        if not isinstance(name, str):
            raise DownloadError(f"{origin}: entry {item!r} has no 'name' string")
        why = _unsafe_name(name)
        if why:
            raise DownloadError(f"{origin}: entry name {name!r} is not allowed ({why})")
        sid = item.get("sequence") or match_sequence_id(name)
        if sid is None:
            continue
        try:
            sid = registry.parse_sequence(sid).id
        except registry.RegistryError as exc:
            raise DownloadError(f"{origin}: entry {name!r}: {exc}") from None
        size, sha = item.get("size"), item.get("sha256")
        if size is not None and (not isinstance(size, int) or isinstance(size, bool) or size < 0):
            raise DownloadError(f"{origin}: entry {name!r}: size {size!r} is not a byte count")
        if sha is not None and not (isinstance(sha, str) and re.fullmatch(r"[0-9a-fA-F]{64}", sha)):
            raise DownloadError(f"{origin}: entry {name!r}: sha256 {sha!r} is not 64 hex digits")
        entries[sid] = _Entry(name, size, sha.lower() if sha else None)
    return entries


@functools.lru_cache(maxsize=1)
def _package_manifest() -> dict[str, _Entry]:
    text = resources.files("helmetposer_data").joinpath("manifest.json").read_text("utf-8")
    return _parse_entries(json.loads(text), "helmetposer_data/manifest.json")


class _HashStore:
    """``ROOT/raw/.hashes.json``: sha256 recorded on first download, plus a verified stamp."""

    def __init__(self, raw: Path) -> None:
        self.path = raw / _HASHES_NAME
        self.lock_path = raw / _LOCKS_DIR / f"{_HASHES_NAME}.lock"

    def _read(self) -> dict[str, dict[str, Any]]:
        try:
            data = json.loads(self.path.read_text("utf-8"))
        except FileNotFoundError:
            return {}
        except (OSError, ValueError) as exc:
            raise DownloadError(
                f"{self.path} is unreadable ({exc}); delete it and run "
                f"`{_cli(self.path.parent.parent)} --verify` "
                "to record the hashes again"
            ) from None
        return data if isinstance(data, dict) else {}

    def get(self, name: str) -> dict[str, Any] | None:
        entry = self._read().get(name)
        return entry if isinstance(entry, dict) and isinstance(entry.get("sha256"), str) else None

    def _update(self, change: Callable[[dict[str, dict[str, Any]]], None]) -> None:
        self.lock_path.parent.mkdir(parents=True, exist_ok=True)
        with filelock.FileLock(str(self.lock_path)):
            data = self._read()
            change(data)
            _write_json_atomic(self.path, data)

    def put(self, name: str, sha256: str, path: Path, source: str) -> None:
        st = path.stat()
        old = self.get(name)
        entry = {
            "sha256": sha256,
            "size": st.st_size,
            "mtime_ns": st.st_mtime_ns,
            "source": old["source"] if old and old["sha256"] == sha256 else source,
            "recorded": old.get("recorded") if old and old["sha256"] == sha256 else _now(),
            "verified": _now(),
        }
        self._update(lambda data: data.__setitem__(name, entry))

    def forget(self, name: str) -> None:
        if self.path.exists():
            self._update(lambda data: data.pop(name, None))


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime())


# --------------------------------------------------------------------------- progress


class _Ui:
    def __init__(self, progress: bool, n_files: int) -> None:
        self.progress = progress
        self.overall = tqdm(
            total=n_files,
            unit="file",
            desc="HelmetPoser",
            disable=not progress,
            file=sys.stderr,
            position=0,
            dynamic_ncols=True,
        )

    def file_bar(self, name: str, total: int | None, initial: int = 0) -> tqdm:
        return tqdm(
            total=total,
            initial=initial,
            unit="B",
            unit_scale=True,
            unit_divisor=1024,
            desc=name,
            disable=not self.progress,
            file=sys.stderr,
            leave=False,
            position=1,
            dynamic_ncols=True,
        )

    def info(self, message: str) -> None:
        tqdm.write(message, file=sys.stderr)

    def close(self) -> None:
        self.overall.close()


# --------------------------------------------------------------------------- checks


def _looks_like_html(head: bytes) -> bool:
    start = head.lstrip(b"\xef\xbb\xbf \t\r\n").lower()
    return start.startswith((b"<!doctype", b"<html"))


def _describe_html(head: bytes) -> str:
    text = head.decode("utf-8", "replace")
    low = text.lower()
    match = re.search(r"<title[^>]*>(.*?)</title>", text, re.S | re.I)
    title = " ".join(html.unescape(match.group(1)).split())[:120] if match else ""
    if "quota" in low or "too many users" in low:
        kind = "Google Drive's download-quota page (too many downloads of this file recently)"
    elif "virus" in low:
        kind = "Google Drive's virus-scan warning page (the file is too large to scan)"
    elif any(w in low for w in ("sign in", "accounts.google.com", "permission", "request access")):
        kind = "a sign-in or permission page (the file is not public, or the link changed)"
    else:
        kind = "a web page"
    return f"{kind}{f', titled {title!r}' if title else ''}"


def _check_head(head: bytes, display: str, advice: str) -> None:
    if _looks_like_html(head):
        raise DownloadError(
            f"{display}: got an HTML page instead of a ROS bag: {_describe_html(head)}. {advice}"
        )
    if not head.startswith(BAG_MAGIC):
        raise DownloadError(
            f"{display} is not a ROS1 bag: it does not start with '#ROSBAG V2.0' "
            f"(first bytes {head[:16]!r}). {advice}"
        )


def _read_head(path: Path) -> bytes:
    with path.open("rb") as fh:
        return fh.read(_HEAD_BYTES)


def _sha256_file(path: Path, ui: _Ui) -> str:
    digest = hashlib.sha256()
    size = path.stat().st_size
    with path.open("rb") as fh, ui.file_bar(f"sha256 {path.name}", size) as bar:
        for block in iter(lambda: fh.read(_CHUNK_BYTES), b""):
            digest.update(block)
            bar.update(len(block))
    return digest.hexdigest()


def _check_disk_space(directory: Path, needed: int | None, display: str) -> None:
    if not needed or needed <= 0:
        return
    free = shutil.disk_usage(directory).free
    if needed + _DISK_MARGIN_BYTES > free:
        raise DownloadError(
            f"not enough free space for {display} in {directory}: it needs "
            f"{_human_size(needed)} (plus {_human_size(_DISK_MARGIN_BYTES)} margin), "
            f"{_human_size(free)} is free. Free some space or choose another --root."
        )


@dataclass(frozen=True)
class _Expect:
    size: int | None
    sha256: str | None
    origin: str  # where the sha256 comes from: "package", "recorded", "mirror", ""


def _inspect_file(
    path: Path, display: str, expect: _Expect, advice: str, ui: _Ui, *, hash_it: bool
) -> str | None:
    """Check size, magic and sha256 of ``path``; return the sha256 (None if not hashed)."""
    size = path.stat().st_size
    _check_head(_read_head(path), display, advice)
    if expect.size is not None and size != expect.size:
        raise DownloadError(
            f"{display} has {size} bytes but {expect.size} are expected "
            f"({'truncated' if size < expect.size else 'too long'}). {advice}"
        )
    if not hash_it:
        return None
    sha = _sha256_file(path, ui)
    if expect.sha256 is not None and sha != expect.sha256:
        where = {
            "package": "the package manifest",
            "recorded": f"the value recorded on first download ({_HASHES_NAME})",
            "mirror": "the mirror's manifest.json",
        }[expect.origin]
        raise DownloadError(
            f"{display}: sha256 mismatch: got {sha}, {where} says {expect.sha256}. "
            "The file is corrupt or a different version. "
            + (
                f"If you trust the new file, rename it back to {path.name} (see below), "
                f"delete its entry from {_HASHES_NAME} and run "
                f"`{_cli(path.parent.parent)} --verify`. "
                if expect.origin == "recorded"
                else ""
            )
            + advice
        )
    return sha


def _inspect_or_quarantine(
    path: Path, target: Path, display: str, expect: _Expect, advice: str, ui: _Ui, *, hash_it: bool
) -> str | None:
    try:
        return _inspect_file(path, display, expect, advice, ui, hash_it=hash_it)
    except DownloadError as exc:
        bad = _quarantine(path, target)
        raise DownloadError(
            f"{exc} The file was moved aside to {bad} and will not be used."
        ) from None


# --------------------------------------------------------------------------- sources


class _Source(Protocol):
    label: str
    unmatched: list[str]
    notes: list[str]

    def prepare(self) -> None: ...
    def expected(self, seq: registry.Sequence) -> _Entry | None: ...
    def advice(self, seq: registry.Sequence) -> str: ...
    def fetch(self, seq: registry.Sequence, part: Path, run: _Run) -> None: ...
    def cleanup(self, part: Path) -> None: ...
    def close(self) -> None: ...


def _transient_http(code: int) -> bool:
    return code in (408, 425, 429) or code >= 500


def _parse_content_range(value: str | None) -> tuple[int | None, int | None, int | None]:
    """``bytes a-b/n`` -> (a, b, n); ``bytes */n`` -> (None, None, n); missing parts None."""
    match = re.fullmatch(r"\s*bytes\s+(?:(\d+)-(\d+)|\*)/(\d+|\*)\s*", value or "")
    if not match:
        return None, None, None
    a, b, n = match.groups()
    return (
        int(a) if a else None,
        int(b) if b else None,
        int(n) if n and n != "*" else None,
    )


def _retry_loop(action: Callable[[], Any], display: str, part: Path | None, ui: _Ui) -> Any:
    """Run ``action`` until it succeeds, retrying transient errors with exponential backoff.

    Attempts that added bytes to ``part`` do not count against the retry budget, so a long
    download over a flaky link keeps going; the total number of attempts stays bounded.
    """
    settings = HTTP_SETTINGS
    failures = attempts = 0
    while True:
        before = part.stat().st_size if part is not None and part.exists() else 0
        attempts += 1
        try:
            return action()
        except _TransientError as exc:
            after = part.stat().st_size if part is not None and part.exists() else 0
            failures = 0 if after > before else failures + 1
            if failures > settings.retries or attempts > 10 * (settings.retries + 1):
                keep = (
                    f" The {after} bytes received are kept in {part}; running the command "
                    "again resumes from there."
                    if part is not None and after
                    else ""
                )
                raise DownloadError(
                    f"{display}: gave up after {attempts} attempts; last error: {exc}.{keep} "
                    "Check your connection, or try another source (--mirror, --from-dir)."
                ) from None
            delay = min(settings.max_backoff_s, settings.backoff_s * 2 ** max(failures - 1, 0))
            ui.info(f"{display}: {exc}; retrying in {delay:.1f} s")
            time.sleep(delay)


class _MirrorSource:
    """A base URL serving ``A_w.bag`` etc. and optionally ``manifest.json``."""

    label = "mirror"

    def __init__(self, base_url: str, ui: _Ui) -> None:
        parts = urlsplit(base_url)
        if parts.scheme not in ("http", "https") or not parts.netloc:
            raise DownloadError(
                f"mirror {base_url!r} is not an http(s) URL; give the base URL that serves "
                "A_w.bag etc., e.g. --mirror https://example.org/helmetposer/"
            )
        self.base = base_url if base_url.endswith("/") else base_url + "/"
        self.ui = ui
        self.session = requests.Session()
        # Byte offsets for Range must count the bytes on disk, so no transfer encoding.
        self.session.headers.update({"Accept-Encoding": "identity", "User-Agent": _USER_AGENT})
        self.entries: dict[str, _Entry] = {}
        self.unmatched: list[str] = []
        self.notes: list[str] = []
        self._prepared = False
        self._error: DownloadError | None = None

    def _timeout(self) -> tuple[float, float]:
        return (HTTP_SETTINGS.connect_timeout_s, HTTP_SETTINGS.read_timeout_s)

    def prepare(self) -> None:
        if self._error is not None:
            raise self._error
        if self._prepared:
            return
        try:
            self.entries = self._load_manifest()
        except DownloadError as exc:
            self._error = exc
            raise
        self._prepared = True

    def _load_manifest(self) -> dict[str, _Entry]:
        url = urljoin(self.base, "manifest.json")

        def attempt() -> requests.Response | None:
            try:
                resp = self.session.get(url, timeout=self._timeout())
            except (requests.ConnectionError, requests.Timeout) as exc:
                raise _TransientError(f"{type(exc).__name__}: {exc}") from exc
            if resp.status_code in (404, 410):
                return None
            if _transient_http(resp.status_code):
                raise _TransientError(f"HTTP {resp.status_code} from {url}")
            if resp.status_code != 200:
                raise DownloadError(f"{url}: HTTP {resp.status_code} {resp.reason}")
            return resp

        resp = _retry_loop(attempt, url, None, self.ui)
        if resp is None:
            self.notes.append(
                f"the mirror has no manifest.json ({url}); sizes and hashes come from the "
                "package manifest or are recorded on first download"
            )
            return {}
        try:
            data = resp.json()
        except ValueError:
            raise DownloadError(
                f"{url} is not JSON (content type {resp.headers.get('Content-Type')!r}); "
                "fix or remove the mirror's manifest.json"
            ) from None
        return _parse_entries(data, url)

    def expected(self, seq: registry.Sequence) -> _Entry | None:
        return self.entries.get(seq.id)

    def url_for(self, seq: registry.Sequence) -> str:
        entry = self.entries.get(seq.id)
        return urljoin(self.base, quote(entry.name if entry else seq.filename))

    def advice(self, seq: registry.Sequence) -> str:
        return (
            f"What to do: check that the mirror serves the raw bag (open {self.url_for(seq)}), "
            "or use another source (the official Drive folder is the default; or --from-dir)."
        )

    def fetch(self, seq: registry.Sequence, part: Path, run: _Run) -> None:
        url = self.url_for(seq)
        entry = self.entries.get(seq.id)
        expected_size = run.expect(seq, entry).size
        _retry_loop(
            lambda: self._attempt(url, seq, part, expected_size, run), seq.filename, part, run.ui
        )

    def _attempt(
        self, url: str, seq: registry.Sequence, part: Path, expected_size: int | None, run: _Run
    ) -> None:
        _fresh_part(part, run.raw)
        offset = part.stat().st_size if part.exists() else 0
        if expected_size is not None and offset > expected_size:
            part.unlink()
            offset = 0
        if expected_size is not None and offset == expected_size and offset:
            return
        headers = {"Range": f"bytes={offset}-"} if offset else {}
        try:
            with self.session.get(
                url, headers=headers, stream=True, timeout=self._timeout()
            ) as resp:
                self._receive(resp, url, seq, part, offset, expected_size, run)
        except (requests.ConnectionError, requests.Timeout) as exc:
            raise _TransientError(f"{type(exc).__name__}: {exc}") from exc
        except requests.exceptions.ChunkedEncodingError as exc:
            raise _TransientError(f"connection broken: {exc}") from exc

    def _receive(
        self,
        resp: requests.Response,
        url: str,
        seq: registry.Sequence,
        part: Path,
        offset: int,
        expected_size: int | None,
        run: _Run,
    ) -> None:
        code = resp.status_code
        if code == 416:
            self._range_not_satisfiable(resp, part, offset, expected_size)
            return
        if _transient_http(code):
            raise _TransientError(f"HTTP {code} {resp.reason} from {url}")
        if code in (404, 410):
            raise DownloadError(
                f"{url}: HTTP {code}: the mirror has no {seq.filename}. Check the mirror URL "
                "(it must serve A_w.bag etc. directly under it), or use another source."
            )
        if code not in (200, 206):
            raise DownloadError(f"{url}: HTTP {code} {resp.reason}. {self.advice(seq)}")
        if "text/html" in resp.headers.get("Content-Type", "").lower():
            head = next(resp.iter_content(_HEAD_BYTES), b"")
            raise DownloadError(
                f"{url}: got an HTML page (Content-Type text/html) instead of {seq.filename}: "
                f"{_describe_html(head)}. {self.advice(seq)}"
            )
        total = self._announced_total(resp)
        if code == 206:
            start, _, _ = _parse_content_range(resp.headers.get("Content-Range"))
            if start != offset:
                part.unlink()
                raise _TransientError(
                    f"the server answered a range starting at {start} instead of {offset}; "
                    "restarting from byte 0"
                )
        elif offset:
            run.ui.info(f"{seq.filename}: the server ignored the Range request; restarting at 0")
            offset = 0
        if expected_size is not None and total is not None and total != expected_size:
            raise DownloadError(
                f"{url} announces {total} bytes but {expected_size} are expected for "
                f"{seq.filename}; the mirror serves a different file. {self.advice(seq)}"
            )
        total = total if total is not None else expected_size
        _check_disk_space(part.parent, None if total is None else total - offset, seq.filename)
        self._write_body(resp, part, offset, total, seq, run)

    @staticmethod
    def _announced_total(resp: requests.Response) -> int | None:
        if resp.status_code == 206:
            return _parse_content_range(resp.headers.get("Content-Range"))[2]
        if resp.headers.get("Content-Encoding", "identity").lower() not in ("identity", ""):
            return None
        length = resp.headers.get("Content-Length")
        return int(length) if length and length.isdigit() else None

    def _write_body(
        self,
        resp: requests.Response,
        part: Path,
        offset: int,
        total: int | None,
        seq: registry.Sequence,
        run: _Run,
    ) -> None:
        head = b""
        with (
            part.open("ab" if offset else "wb") as fh,
            run.ui.file_bar(seq.filename, total, offset) as bar,
        ):
            for chunk in resp.iter_content(_NET_CHUNK_BYTES):
                if offset == 0 and len(head) < len(BAG_MAGIC):
                    head += chunk
                    if len(head) >= len(BAG_MAGIC):
                        self._check_start(head, part, seq)
                fh.write(chunk)
                bar.update(len(chunk))
            fh.flush()
            os.fsync(fh.fileno())
        if offset == 0 and len(head) < len(BAG_MAGIC):
            self._check_start(head, part, seq)
        size = part.stat().st_size
        if total is not None and size < total:
            raise _TransientError(f"connection closed after {size} of {total} bytes")
        if total is not None and size > total:
            part.unlink()
            raise _TransientError(f"received {size} bytes, more than the {total} announced")

    def _check_start(self, head: bytes, part: Path, seq: registry.Sequence) -> None:
        try:
            _check_head(head, f"{self.url_for(seq)}", self.advice(seq))
        except DownloadError:
            _discard(part)
            raise

    @staticmethod
    def _range_not_satisfiable(
        resp: requests.Response, part: Path, offset: int, expected_size: int | None
    ) -> None:
        """HTTP 416: our partial file already reaches (or passes) the end of the remote file."""
        total = _parse_content_range(resp.headers.get("Content-Range"))[2]
        total = total if total is not None else expected_size
        if total is None or offset == total:
            return  # complete; the verification that follows decides whether it is good
        part.unlink()
        raise _TransientError(
            f"HTTP 416: the partial file ({offset} bytes) does not fit the remote file "
            f"({total} bytes); restarting from byte 0"
        )

    def cleanup(self, part: Path) -> None:
        """Nothing to clean: the mirror writes only ``part``."""

    def close(self) -> None:
        self.session.close()


@dataclass(frozen=True)
class _Remote:
    file_id: str
    name: str

    @property
    def is_zip(self) -> bool:
        return self.name.lower().endswith(".zip")


def _import_gdown() -> Any:
    try:
        import gdown
    except ImportError as exc:  # pragma: no cover - gdown is a dependency
        raise DownloadError(
            f"the Google Drive source needs gdown ({exc}); `pip install gdown`, or use "
            "--mirror / --from-dir"
        ) from None
    return gdown


def _supported_kwargs(func: Callable[..., Any], **kwargs: Any) -> dict[str, Any]:
    """Keep only the keyword arguments ``func`` accepts (gdown grew options over versions)."""
    try:
        params = inspect.signature(func).parameters
    except (TypeError, ValueError):
        return kwargs
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return kwargs
    return {k: v for k, v in kwargs.items() if k in params}


def _drive_advice() -> str:
    return (
        "What to do: wait (Drive's per-file download quota resets within about a day) and run "
        "the command again; finished bags are kept. Or open "
        f"{DRIVE_FOLDER_URL} in a browser, download the bags there, and import them with "
        f"`{_CLI} --from-dir DIR`."
    )


def _drive_failure(exc: BaseException, what: str) -> DownloadError:
    """Translate an exception raised by gdown (or requests under it) into a DownloadError."""
    gdown = _import_gdown()
    message = " ".join(str(exc).split())
    name = type(exc).__name__
    if name == "FolderContentsMaximumLimitError":
        return DownloadError(
            f"Google Drive: {what}: the folder lists more files than this gdown version can "
            f"page through ({message}). Upgrade gdown (`pip install -U gdown`), or download "
            f"the bags in a browser from {DRIVE_FOLDER_URL} and use `{_CLI} --from-dir DIR`."
        )
    if isinstance(exc, gdown.exceptions.FileURLRetrievalError):
        low = message.lower()
        reason = (
            "the file's download quota is exhausted (too many downloads recently)"
            if "too many" in low or "quota" in low
            else "Drive would not hand out the file (download quota reached, or permissions)"
        )
        return DownloadError(
            f"Google Drive refused {what}: {reason}. gdown: {message}. " + _drive_advice()
        )
    if isinstance(exc, requests.HTTPError) and exc.response is not None:
        code = exc.response.status_code
        reason = {
            403: "access denied (quota reached or permissions changed)",
            404: "not found (the file was moved or deleted)",
            429: "rate limited (too many requests)",
        }.get(code, f"HTTP {code}")
        return DownloadError(f"Google Drive: {what}: {reason}. " + _drive_advice())
    if isinstance(exc, requests.RequestException):
        return DownloadError(
            f"Google Drive: {what}: network error ({name}: {message}). Check your connection "
            "and proxy settings (HTTPS_PROXY), then run the command again (partial downloads "
            "resume); or use --mirror / --from-dir."
        )
    if isinstance(exc, gdown.exceptions.DownloadError):
        return DownloadError(f"Google Drive: {what} failed: {message}. " + _drive_advice())
    return DownloadError(f"Google Drive: {what} failed ({name}: {message}). " + _drive_advice())


def _gdown_errors() -> tuple[type[BaseException], ...]:
    gdown = _import_gdown()
    extra = getattr(gdown.exceptions, "FolderContentsMaximumLimitError", None)
    errors: list[type[BaseException]] = [gdown.exceptions.DownloadError, requests.RequestException]
    if isinstance(extra, type) and issubclass(extra, BaseException):
        errors.append(extra)
    return tuple(errors)


class _DriveSource:
    """The official Google Drive folder, listed and downloaded with gdown."""

    label = "drive"

    def __init__(self, ui: _Ui, folder_id: str = DRIVE_FOLDER_ID) -> None:
        self.ui = ui
        self.folder_id = folder_id
        self.remote: dict[str, list[_Remote]] = {}
        self.unmatched: list[str] = []
        self.notes: list[str] = []
        self.n_listed = 0
        self._prepared = False
        self._error: DownloadError | None = None

    def prepare(self) -> None:
        if self._error is not None:
            raise self._error
        if self._prepared:
            return
        try:
            self._list()
        except DownloadError as exc:
            self._error = exc
            raise
        self._prepared = True

    def _list(self) -> None:
        gdown = _import_gdown()
        kwargs = _supported_kwargs(
            gdown.download_folder,
            skip_download=True,
            quiet=True,
            timeout=(HTTP_SETTINGS.connect_timeout_s, HTTP_SETTINGS.read_timeout_s),
        )
        try:
            entries = gdown.download_folder(id=self.folder_id, **kwargs)
        except _gdown_errors() as exc:
            raise _drive_failure(exc, f"listing the folder {DRIVE_FOLDER_URL}") from None
        for item in entries or []:
            file_id = getattr(item, "id", None)
            name = str(getattr(item, "path", None) or getattr(item, "local_path", "") or "")
            if not file_id or not name:
                continue
            self.n_listed += 1
            why = _unsafe_name(name)
            if why:
                self.unmatched.append(f"drive:{name} (rejected: {why})")
                continue
            lower = name.lower()
            sid = match_sequence_id(name) if lower.endswith((".bag", ".zip")) else None
            if sid is None:
                self.unmatched.append(f"drive:{name} (matches no sequence)")
                continue
            self.remote.setdefault(sid, []).append(_Remote(str(file_id), name))

    def expected(self, seq: registry.Sequence) -> _Entry | None:
        return None

    def advice(self, seq: registry.Sequence) -> str:
        return _drive_advice()

    def _pick(self, seq: registry.Sequence) -> _Remote:
        candidates = self.remote.get(seq.id, [])
        if not candidates:
            raise DownloadError(
                f"{seq.filename} is not in the Google Drive folder {DRIVE_FOLDER_URL} "
                f"(it lists {self.n_listed} files, none named like {seq.id}). If the folder "
                f"changed, download the bag in a browser and use `{_CLI} --from-dir DIR`."
            )
        bags = [c for c in candidates if not c.is_zip] or candidates
        if len(bags) > 1:
            raise DownloadError(
                f"the Drive folder has several files for {seq.id}: "
                + ", ".join(c.name for c in bags)
                + f"; download the right one in a browser and use `{_CLI} --from-dir DIR`."
            )
        return bags[0]

    def fetch(self, seq: registry.Sequence, part: Path, run: _Run) -> None:
        self.prepare()
        remote = self._pick(seq)
        if not remote.is_zip:
            self._gdown_file(remote, part, run, seq.filename)
            return
        archive = part.with_name(f"{seq.id}.zip.part")
        self._gdown_file(remote, archive, run, remote.name)
        try:
            members, unmatched, rejected = _zip_members(archive, f"drive:{remote.name}")
            self.unmatched += unmatched + rejected
            chosen = [m for m in members if m.sequence_id == seq.id]
            if len(chosen) != 1:
                raise DownloadError(
                    f"drive:{remote.name} holds {len(chosen)} bags for {seq.id}; expected one. "
                    f"Download it in a browser and use `{_CLI} --from-dir DIR`."
                )
            _extract_member(archive, chosen[0], part, run)
        finally:
            _discard(archive)
            self.cleanup(archive)

    def _gdown_file(self, remote: _Remote, out: Path, run: _Run, display: str) -> None:
        gdown = _import_gdown()
        _fresh_part(out, run.raw)
        # gdown skips an existing output as complete; ours could be a truncated mirror
        # transfer, so start clean. gdown resumes from its own partial file instead.
        _discard(out)
        checked = False
        with run.ui.file_bar(display, None) as bar:

            def progress(done: int, total: int | None) -> None:
                nonlocal checked
                if total is not None and bar.total != total:
                    bar.total = total
                if not checked and total:
                    _check_disk_space(out.parent, total - done, display)
                    checked = True
                bar.update(done - bar.n)

            kwargs = _supported_kwargs(
                gdown.download,
                quiet=True,
                resume=True,
                progress=progress,
                retries=HTTP_SETTINGS.retries,
                timeout=(HTTP_SETTINGS.connect_timeout_s, HTTP_SETTINGS.read_timeout_s),
            )
            try:
                gdown.download(id=remote.file_id, output=str(out), **kwargs)
            except _gdown_errors() as exc:
                raise _drive_failure(exc, f"downloading {display}") from None
        if not out.is_file():
            raise DownloadError(
                f"Google Drive: gdown returned without writing {out} for {display}. "
                + _drive_advice()
            )

    def cleanup(self, part: Path) -> None:
        """Remove gdown's own partial files (``NAME`` + 8 characters + ``.part``)."""
        for leftover in part.parent.glob(f"{glob.escape(part.name)}????????.part"):
            _discard(leftover)

    def close(self) -> None:
        """Nothing to close: gdown opens a session per call."""


@dataclass(frozen=True)
class _Member:
    archive: Path
    member: str
    sequence_id: str
    size: int


def _zip_members(archive: Path, display: str) -> tuple[list[_Member], list[str], list[str]]:
    """Bags inside a zip, matched to sequences; plus unmatched and rejected member names."""
    members: list[_Member] = []
    unmatched: list[str] = []
    rejected: list[str] = []
    try:
        with zipfile.ZipFile(archive) as zf:
            infos = [i for i in zf.infolist() if not i.is_dir()]
    except (zipfile.BadZipFile, OSError) as exc:
        return [], [f"{display} (not a readable zip archive: {exc})"], []
    bags: list[zipfile.ZipInfo] = []
    for info in infos:
        why = _unsafe_name(info.filename)
        if why is None and stat.S_ISLNK(info.external_attr >> 16):
            why = "symbolic link"
        if why:
            rejected.append(f"{display}!{info.filename} (rejected: {why})")
        elif info.filename.lower().endswith(".bag"):
            bags.append(info)
        else:
            unmatched.append(f"{display}!{info.filename} (not a .bag file)")
    archive_id = match_sequence_id(archive.name)
    for info in bags:
        sid = match_sequence_id(info.filename) or (archive_id if len(bags) == 1 else None)
        if sid is None:
            unmatched.append(f"{display}!{info.filename} (name matches no sequence)")
        else:
            members.append(_Member(archive, info.filename, sid, info.file_size))
    return members, unmatched, rejected


def _copy_stream(src: BinaryIO, part: Path, bar: tqdm) -> None:
    with part.open("wb") as dst:
        for block in iter(lambda: src.read(_CHUNK_BYTES), b""):
            dst.write(block)
            bar.update(len(block))
        dst.flush()
        os.fsync(dst.fileno())


def _extract_member(archive: Path, member: _Member, part: Path, run: _Run) -> None:
    _fresh_part(part, run.raw)
    _check_disk_space(part.parent, member.size, member.member)
    try:
        with (
            zipfile.ZipFile(archive) as zf,
            zf.open(member.member) as src,
            run.ui.file_bar(PurePosixPath(member.member).name, member.size) as bar,
        ):
            _copy_stream(src, part, bar)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError) as exc:
        _discard(part)
        raise DownloadError(
            f"{archive}!{member.member}: the archive is corrupt ({exc}); download it again"
        ) from None


@dataclass(frozen=True)
class _Local:
    path: Path
    display: str
    member: _Member | None = None


class _LocalSource:
    """A folder of bags (or zip archives) downloaded by hand."""

    label = "from-dir"

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory).expanduser().absolute()
        if not self.directory.is_dir():
            raise DownloadError(
                f"--from-dir {self.directory} is not a directory; give the folder that holds "
                "the bags (or the zip archives) you downloaded"
            )
        self.found: dict[str, list[_Local]] = {}
        self.unmatched: list[str] = []
        self.notes: list[str] = []
        self._prepared = False

    def prepare(self) -> None:
        if self._prepared:
            return
        for path in sorted(self._files()):
            self._classify(path)
        self._prepared = True

    def _files(self) -> Iterator[Path]:
        for dirpath, _dirs, names in os.walk(self.directory):
            for name in names:
                yield Path(dirpath) / name

    def _classify(self, path: Path) -> None:
        display = str(path.relative_to(self.directory))
        lower = path.name.lower()
        if lower.endswith(_INCOMPLETE_SUFFIXES):
            self.unmatched.append(f"{display} (incomplete download: let the browser finish it)")
        elif lower.endswith(".bag"):
            sid = match_sequence_id(path.name)
            if sid is None:
                self.unmatched.append(f"{display} (name matches no sequence)")
            else:
                self.found.setdefault(sid, []).append(_Local(path, display))
        elif lower.endswith(".zip"):
            members, unmatched, rejected = _zip_members(path, display)
            self.unmatched += unmatched + rejected
            for m in members:
                self.found.setdefault(m.sequence_id, []).append(
                    _Local(path, f"{display}!{m.member}", m)
                )
        else:
            self.unmatched.append(f"{display} (not a .bag or .zip file)")

    def expected(self, seq: registry.Sequence) -> _Entry | None:
        return None

    def advice(self, seq: registry.Sequence) -> str:
        return (
            "What to do: this is not the bag. Browsers save Google Drive's quota or virus-scan "
            f"page under the file's name; open {DRIVE_FOLDER_URL} again, confirm the download "
            f"('Download anyway'), and import the new file with --from-dir."
        )

    def _pick(self, seq: registry.Sequence) -> _Local:
        candidates = self.found.get(seq.id, [])
        if not candidates:
            raise DownloadError(
                f"no file for {seq.id} in {self.directory} (looked for names like "
                f"{seq.filename}, {seq.id.lower()}.bag, {seq.subject.id}-{seq.motion.name}.bag, "
                "or a .zip holding them); see the unmatched names listed below"
            )
        plain = [c for c in candidates if c.member is None] or candidates
        if len(plain) > 1:
            raise DownloadError(
                f"several files in {self.directory} match {seq.id}: "
                + ", ".join(c.display for c in plain)
                + "; keep one, or move the others out of the folder"
            )
        return plain[0]

    def fetch(self, seq: registry.Sequence, part: Path, run: _Run) -> None:
        self.prepare()
        chosen = self._pick(seq)
        display = str(self.directory / chosen.display)
        if chosen.member is not None:
            with zipfile.ZipFile(chosen.path) as zf, zf.open(chosen.member.member) as src:
                head = src.read(_HEAD_BYTES)
            _check_head(head, display, self.advice(seq))
            _extract_member(chosen.path, chosen.member, part, run)
            return
        _check_head(_read_head(chosen.path), display, self.advice(seq))
        self._link_or_copy(chosen.path.resolve(), part, run)

    @staticmethod
    def _link_or_copy(src: Path, part: Path, run: _Run) -> None:
        _fresh_part(part, run.raw)
        _discard(part)
        if src.stat().st_dev == part.parent.stat().st_dev:
            with contextlib.suppress(OSError):
                os.link(src, part)
                return
        size = src.stat().st_size
        _check_disk_space(part.parent, size, src.name)
        with src.open("rb") as fh, run.ui.file_bar(src.name, size) as bar:
            _copy_stream(fh, part, bar)

    def cleanup(self, part: Path) -> None:
        """Nothing to clean: the import writes only ``part``."""

    def close(self) -> None:
        """Nothing to close."""


# --------------------------------------------------------------------------- the run


@dataclass
class _Run:
    root: Path
    raw: Path
    force: bool
    verify: bool
    ui: _Ui
    hashes: _HashStore
    notes: list[str] = field(default_factory=list)

    def expect(self, seq: registry.Sequence, source_entry: _Entry | None) -> _Expect:
        """What a new download must match: package manifest, then record, then mirror."""
        pkg = _package_manifest().get(seq.id)
        rec = self.hashes.get(seq.filename)
        size = pkg.size if pkg else None
        if pkg is not None and pkg.sha256:
            return _Expect(size, pkg.sha256, "package")
        if rec is not None:
            return _Expect(size if size is not None else rec.get("size"), rec["sha256"], "recorded")
        if source_entry is not None:
            size = size if size is not None else source_entry.size
            return _Expect(size, source_entry.sha256, "mirror" if source_entry.sha256 else "")
        return _Expect(size, None, "")


@contextlib.contextmanager
def _target_lock(raw: Path, target: Path, ui: _Ui) -> Iterator[bool]:
    """Hold the lock of ``target``; yields whether another process held it first."""
    lock_file = raw / _LOCKS_DIR / f"{target.name}.lock"
    lock_file.parent.mkdir(parents=True, exist_ok=True)
    lock = filelock.FileLock(str(lock_file))
    waited = False
    try:
        lock.acquire(timeout=0)
    except filelock.Timeout:
        waited = True
        ui.info(f"{target.name}: another process is working on it ({lock_file}); waiting")
        lock.acquire()
    try:
        yield waited
    finally:
        lock.release()


def _describe_hash(sha: str | None, expect: _Expect, recorded_now: bool) -> str:
    if sha is None:
        return "size and ROS magic checked (sha256 not checked: verify=False)"
    if expect.origin == "package":
        return "sha256 matches the package manifest"
    if expect.origin == "recorded" and not recorded_now:
        return f"sha256 matches the value recorded on first download ({_HASHES_NAME})"
    prefix = "sha256 matches the mirror's manifest; " if expect.origin == "mirror" else ""
    return f"{prefix}recorded sha256 {sha} (not yet in the package manifest)"


def _check_installed(
    seq: registry.Sequence, target: Path, run: _Run, *, full: bool
) -> tuple[str, str]:
    """Check a bag already at its final place; return (sha256, how it was checked).

    Raises:
        DownloadError: It failed a check; it has been moved aside.
    """
    pkg = _package_manifest().get(seq.id)
    rec = run.hashes.get(target.name)
    st = target.stat()
    if (
        not full
        and rec is not None
        and rec.get("size") == st.st_size
        and rec.get("mtime_ns") == st.st_mtime_ns
        and (pkg is None or pkg.sha256 is None or pkg.sha256 == rec["sha256"])
    ):
        return rec["sha256"], "verified earlier (size and modification time unchanged)"
    if pkg is not None and pkg.sha256:
        expect = _Expect(pkg.size, pkg.sha256, "package")
    elif rec is not None:
        expect = _Expect(
            rec.get("size") if pkg is None or pkg.size is None else pkg.size,
            rec["sha256"],
            "recorded",
        )
    else:
        expect = _Expect(pkg.size if pkg else None, None, "")
    advice = f"Download it again with `{_cli(run.root)} --sequences {seq.id}`."
    sha = _inspect_or_quarantine(target, target, str(target), expect, advice, run.ui, hash_it=True)
    assert sha is not None
    run.hashes.put(target.name, sha, target, rec["source"] if rec else "found on disk")
    return sha, _describe_hash(sha, expect, recorded_now=expect.sha256 is None)


def _reuse_existing(
    seq: registry.Sequence, target: Path, run: _Run, waited: bool
) -> FileResult | None:
    if not target.exists():
        return None
    size = target.stat().st_size
    if not run.verify:
        return FileResult(
            seq.id,
            "skipped",
            target,
            size,
            None,
            "disk",
            "already present (not checked: verify=False)",
        )
    try:
        sha, how = _check_installed(seq, target, run, full=False)
    except DownloadError as exc:
        run.ui.info(f"{exc} Downloading it again.")
        run.notes.append(f"{seq.id}: the bag on disk failed its check and was replaced: {exc}")
        return None
    by_other = " (another process finished it while this one waited)" if waited else ""
    return FileResult(
        seq.id, "skipped", target, size, sha, "disk", f"already present, {how}{by_other}"
    )


def _fetch_and_install(
    seq: registry.Sequence, target: Path, run: _Run, source: _Source
) -> FileResult:
    part = target.with_name(target.name + ".part")
    source.prepare()
    if run.force:
        _discard(part)
        source.cleanup(part)
        run.hashes.forget(target.name)
    expect = run.expect(seq, source.expected(seq))
    if expect.size is not None:
        have = part.stat().st_size if part.exists() else 0
        _check_disk_space(run.raw, expect.size - have, seq.filename)
    source.fetch(seq, part, run)
    display = f"{seq.filename} ({source.label})"
    sha = _inspect_or_quarantine(
        part, target, display, expect, source.advice(seq), run.ui, hash_it=run.verify
    )
    os.replace(part, target)
    source.cleanup(part)
    if sha is not None:
        run.hashes.put(target.name, sha, target, source.label)
    detail = _describe_hash(sha, expect, recorded_now=expect.origin in ("", "mirror"))
    run.ui.info(f"{target.name}: {detail}")
    return FileResult(seq.id, "done", target, target.stat().st_size, sha, source.label, detail)


def _obtain(seq: registry.Sequence, run: _Run, source: _Source) -> FileResult:
    target = raw_bag_path(run.root, seq.id)
    try:
        with _target_lock(run.raw, target, run.ui) as waited:
            if not run.force:
                present = _reuse_existing(seq, target, run, waited)
                if present is not None:
                    return present
            return _fetch_and_install(seq, target, run, source)
    except DownloadError as exc:
        return FileResult(seq.id, "failed", target, source=source.label, detail=str(exc))
    except OSError as exc:
        return FileResult(
            seq.id,
            "failed",
            target,
            source=source.label,
            detail=f"{seq.filename}: {exc}. Check that {run.raw} is writable and has free space.",
        )


def _make_raw(root: Path) -> Path:
    raw = root / "raw"
    try:
        raw.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DownloadError(
            f"cannot create {raw} ({exc.strerror or exc}); choose a writable --root "
            "(or set HELMETPOSER_ROOT)"
        ) from None
    return raw


def _make_source(mirror: str | None, from_dir: str | os.PathLike[str] | None, ui: _Ui) -> _Source:
    if mirror and from_dir:
        raise DownloadError("give either a mirror or --from-dir, not both")
    if from_dir is not None:
        return _LocalSource(from_dir)
    mirror = mirror or os.environ.get("HELMETPOSER_MIRROR") or None
    return _MirrorSource(mirror, ui) if mirror else _DriveSource(ui)


def download(
    root: str | os.PathLike[str] | None = None,
    sequences: str | Iterable[str] | None = None,
    *,
    subjects: str | Iterable[str] | None = None,
    motions: str | Iterable[str] | None = None,
    mirror: str | None = None,
    from_dir: str | os.PathLike[str] | None = None,
    force: bool = False,
    verify: bool = True,
    progress: bool = True,
) -> DownloadSummary:
    """Download (or import) the selected bags into ``ROOT/raw`` and verify them.

    Bags already present and verified are skipped. Per-file failures do not raise: they are
    in the summary (call :meth:`DownloadSummary.raise_for_failures` to turn them into an error).

    Args:
        root: Dataset root; ``None`` means :func:`default_root`.
        sequences: Sequence ids (``"A_w,B_r"`` or a list); ``None`` means all.
        subjects: Subject letters to keep (``"A,B"``).
        motions: Motions to keep (``"w,r"``).
        mirror: Base URL of an HTTP(S) mirror; default env ``HELMETPOSER_MIRROR``, else the
            official Google Drive folder.
        from_dir: Import bags (or zips) downloaded by hand from this folder instead.
        force: Download again even when a verified bag is present.
        verify: Check sha256 (and record unknown hashes). ``False`` checks size and magic only.
        progress: Show tqdm bars (per file and overall) on stderr.

    Returns:
        One result per selected sequence, plus unmatched names from the source.

    Raises:
        RegistryError: A subject, motion or sequence id is unknown.
        DownloadError: The root cannot be created, or the source arguments are invalid.
    """
    chosen = registry.select_sequences(subjects=subjects, motions=motions, sequences=sequences)
    root_path = _resolve_root(root)
    raw = _make_raw(root_path)
    ui = _Ui(progress, len(chosen))
    try:
        source = _make_source(mirror, from_dir, ui)
    except DownloadError:
        ui.close()
        raise
    run = _Run(root_path, raw, force, verify, ui, _HashStore(raw))
    results: list[FileResult] = []
    try:
        if isinstance(source, _LocalSource):
            source.prepare()
            if sequences is None and subjects is None and motions is None:
                chosen = _only_found(chosen, source, raw)
        for seq in chosen:
            ui.overall.set_postfix_str(seq.id)
            results.append(_obtain(seq, run, source))
            ui.overall.update(1)
    finally:
        ui.close()
        source.close()
    return DownloadSummary(root_path, results, list(source.unmatched), source.notes + run.notes)


def _only_found(
    chosen: list[registry.Sequence], source: _LocalSource, raw: Path
) -> list[registry.Sequence]:
    """With no selection, ``--from-dir`` imports what the folder holds; the rest is a note.

    A user who downloaded a few bags in a browser asks for those, not for all 30: listing 27
    "failures" would bury the real ones. Bags already in the root are still verified.
    """
    kept = [s for s in chosen if s.id in source.found or (raw / s.filename).exists()]
    if not kept:
        shown = "; ".join(source.unmatched[:10]) or "the folder holds no files"
        raise DownloadError(
            f"--from-dir {source.directory}: no file there matches a sequence id ({shown}); "
            "name the bags like A_w.bag (or a zip of them), or pass --sequences"
        )
    absent = [s.id for s in chosen if s not in kept]
    if absent:
        source.notes.append(
            f"{len(absent)} sequences are neither in {source.directory} nor in {raw} and were "
            f"not imported ({', '.join(absent)}); name them with --sequences to make their "
            "absence an error"
        )
    return kept


def verify(
    root: str | os.PathLike[str] | None = None,
    sequences: str | Iterable[str] | None = None,
    *,
    progress: bool = False,
) -> DownloadSummary:
    """Re-hash every bag on disk and compare with the package manifest or the recorded hash.

    A bag that fails is moved aside (``A_w.bag.bad-<timestamp>``). Unknown hashes are recorded.

    Args:
        root: Dataset root; ``None`` means :func:`default_root`.
        sequences: Sequences to check; ``None`` means every bag present (missing ones are
            then not an error). Explicitly named sequences that are missing fail.
        progress: Show a hashing bar per file.

    Returns:
        ``verified`` or ``failed`` per sequence checked.

    Raises:
        RegistryError: A sequence id is unknown.
    """
    root_path = _resolve_root(root)
    raw = root_path / "raw"
    explicit = sequences is not None
    chosen = (
        registry.select_sequences(sequences=sequences)
        if explicit
        else [s for s in registry.SEQUENCES.values() if raw_bag_path(root_path, s.id).exists()]
    )
    summary = DownloadSummary(root_path)
    if not chosen:
        summary.notes.append(f"no bags found under {raw}")
        return summary
    ui = _Ui(progress, len(chosen))
    run = _Run(root_path, raw, False, True, ui, _HashStore(raw))
    try:
        for seq in chosen:
            summary.results.append(_verify_one(seq, run))
            ui.overall.update(1)
    finally:
        ui.close()
    return summary


def _verify_one(seq: registry.Sequence, run: _Run) -> FileResult:
    target = raw_bag_path(run.root, seq.id)
    if not target.exists():
        return FileResult(
            seq.id,
            "failed",
            target,
            source="disk",
            detail=f"missing: {target} does not exist; download it with "
            f"`{_cli(run.root)} --sequences {seq.id}`",
        )
    try:
        with _target_lock(run.raw, target, run.ui):
            size = target.stat().st_size
            sha, how = _check_installed(seq, target, run, full=True)
    except DownloadError as exc:
        return FileResult(seq.id, "failed", target, source="disk", detail=str(exc))
    return FileResult(seq.id, "verified", target, size, sha, "disk", how)


def inventory(
    root: str | os.PathLike[str] | None = None,
    sequences: str | Iterable[str] | None = None,
    *,
    subjects: str | Iterable[str] | None = None,
    motions: str | Iterable[str] | None = None,
) -> DownloadSummary:
    """Status of the selected bags on disk, without downloading or hashing anything.

    Statuses: ``verified`` (checked before and unchanged since), ``present`` (not verified
    yet), ``partial`` (an interrupted download to resume), ``missing``.

    Raises:
        RegistryError: A subject, motion or sequence id is unknown.
    """
    root_path = _resolve_root(root)
    raw = root_path / "raw"
    store = _HashStore(raw)
    summary = DownloadSummary(root_path)
    for seq in registry.select_sequences(subjects=subjects, motions=motions, sequences=sequences):
        summary.results.append(_inventory_one(seq, raw / seq.filename, store))
    return summary


def _inventory_one(seq: registry.Sequence, target: Path, store: _HashStore) -> FileResult:
    pkg = _package_manifest().get(seq.id)
    pkg_sha = pkg.sha256 if pkg else None
    if target.exists():
        st = target.stat()
        rec = store.get(target.name)
        fresh = (
            rec is not None
            and rec.get("size") == st.st_size
            and rec.get("mtime_ns") == st.st_mtime_ns
            and (pkg_sha is None or pkg_sha == rec["sha256"])
        )
        if fresh:
            assert rec is not None
            known = "package manifest" if pkg_sha else "recorded, not in the package manifest"
            detail = f"sha256 {rec['sha256'][:16]}... ({known}); checked {rec.get('verified')}"
            return FileResult(seq.id, "verified", target, st.st_size, rec["sha256"], "disk", detail)
        why = "changed since its last check" if rec else "never checked"
        return FileResult(
            seq.id,
            "present",
            target,
            st.st_size,
            None,
            "disk",
            f"{why}; run `{_cli(target.parent.parent)} --verify`",
        )
    partials = [target.with_name(target.name + ".part")]
    partials += sorted(target.parent.glob(f"{glob.escape(target.name)}.part????????.part"))
    partial = next((p for p in partials if p.exists()), None)
    if partial is not None:
        return FileResult(
            seq.id,
            "partial",
            target,
            partial.stat().st_size,
            None,
            "disk",
            f"interrupted download {partial.name}; downloading again resumes it",
        )
    size = f"{_human_size(pkg.size)} expected" if pkg and pkg.size else "size not yet known"
    return FileResult(seq.id, "missing", target, None, None, "", size)


# --------------------------------------------------------------------------- command line


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=_CLI,
        description=(
            "Download the HelmetPoser bags into ROOT/raw from the official Google Drive folder, "
            "an HTTP(S) mirror, or a folder of files downloaded by hand; verified by sha256 "
            "and resumable."
        ),
    )
    parser.add_argument(
        "--root",
        help="dataset root (default: $HELMETPOSER_ROOT, else "
        "$XDG_CACHE_HOME/helmetposer or ~/.cache/helmetposer)",
    )
    parser.add_argument("--subjects", help="subjects to keep, e.g. A,B (default: all)")
    parser.add_argument("--motions", help="motions to keep: w (walk), r (run), c (stairs)")
    parser.add_argument("--sequences", help="sequence ids, e.g. A_w,D_c")
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--mirror",
        help="base URL of an HTTP(S) mirror (default: "
        "$HELMETPOSER_MIRROR, else the official Google Drive folder)",
    )
    source.add_argument(
        "--from-dir", metavar="DIR", help="import bags or zips downloaded by hand from DIR"
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--list", action="store_true", help="show each sequence's status on disk; download nothing"
    )
    mode.add_argument(
        "--verify",
        action="store_true",
        help="re-check the sha256 of every bag on disk; download nothing",
    )
    parser.add_argument(
        "--force", action="store_true", help="download again even if a verified bag is present"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    return parser


def _selection(args: argparse.Namespace) -> list[str] | None:
    if args.subjects is None and args.motions is None and args.sequences is None:
        return None
    chosen = registry.select_sequences(args.subjects, args.motions, args.sequences)
    return [s.id for s in chosen]


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit status (0 ok, 1 failures, 2 bad usage)."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    if (args.list or args.verify) and (args.mirror or args.from_dir or args.force):
        parser.error("--list and --verify only look at the disk: drop --mirror/--from-dir/--force")
    try:
        if args.list:
            summary = inventory(args.root, _selection(args))
        elif args.verify:
            summary = verify(args.root, _selection(args), progress=not args.no_progress)
        else:
            summary = download(
                args.root,
                args.sequences,
                subjects=args.subjects,
                motions=args.motions,
                mirror=args.mirror,
                from_dir=args.from_dir,
                force=args.force,
                progress=not args.no_progress,
            )
    except registry.RegistryError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except DownloadError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted; partial files are kept and resume next time", file=sys.stderr)
        return 130
    print(summary.format_table())
    return 0 if summary.ok else 1


if __name__ == "__main__":
    sys.exit(main())
