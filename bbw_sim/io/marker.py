"""The completion marker, ``<stem>.complete.json``: written last, once every other file of the trial is
flushed, fsynced and closed: the names, byte sizes and SHA-256 of the trial's files and its row count.
A trial folder without it is incomplete (cut by a crash, a full disk or a write error);
:func:`check_complete` says whether a folder is complete."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from ..errors import UserError
from .files import LogWriteError, fsync_folder, write_new_synced

MARKER_SUFFIX = ".complete.json"  # <stem>.complete.json: the completion marker
MARKER_FORMAT = 1  # version of the marker's layout
HASH_CHUNK_BYTES = 1 << 20  # files are hashed in chunks of this size (the real-time writer beats between them)


def marker_name(stem: str = "trial") -> str:
    return f"{stem}{MARKER_SUFFIX}"


def file_digest(path: str | Path, beat: Callable[[], None] | None = None) -> tuple[int, str]:
    """(size in bytes, SHA-256 hex) of a file, read in chunks (``beat`` is called after each)."""
    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as f:
        while True:
            chunk = f.read(HASH_CHUNK_BYTES)
            if not chunk:
                break
            h.update(chunk)
            n += len(chunk)
            if beat is not None:
                beat()
    return n, h.hexdigest()


def write_marker(
    folder: str | Path,
    stem: str,
    files: Iterable[str],
    rows: int,
    beat: Callable[[], None] | None = None,
    digests: dict[str, tuple[int, str]] | None = None,
) -> Path:
    """Write ``<stem>.complete.json`` in ``folder`` -- call it only once ``files`` (names in
    ``folder``) are flushed, fsynced and closed -- then fsync it and the folder.  Raises
    :class:`LogWriteError` if it cannot be written (then the trial has no marker).  ``digests``:
    (bytes, SHA-256) of some of the files, taken from the bytes as they were written (those files are
    not read back to be hashed)."""
    folder = Path(folder)
    listed = []
    for name in files:
        p = folder / name
        try:
            size, sha = (digests or {}).get(name) or file_digest(p, beat)
        except OSError as exc:
            raise LogWriteError(p, exc) from None
        listed.append({"name": name, "bytes": size, "sha256": sha})
    rec = {"complete": True, "format": MARKER_FORMAT, "stem": stem, "rows": int(rows), "files": listed}
    path = folder / marker_name(stem)
    if path.exists():
        raise UserError(f"{path} already exists; logs are never overwritten: choose another --out")
    try:
        write_new_synced(path, "x", lambda f: f.write(json.dumps(rec, indent=1) + "\n"))
    except OSError as exc:
        _remove_quietly(path)  # a torn marker must not look like one
        raise LogWriteError(path, exc) from None
    fsync_folder(folder)
    return path


def _remove_quietly(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def read_marker(folder: str | Path, stem: str = "trial") -> dict[str, Any] | None:
    """The completion marker of the trial in ``folder``, or None if there is none (or it is torn)."""
    try:
        rec = json.loads((Path(folder) / marker_name(stem)).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return rec if isinstance(rec, dict) and rec.get("complete") is True else None


def check_complete(folder: str | Path, stem: str = "trial", hashes: bool = True) -> str | None:
    """None if the trial in ``folder`` is complete (its marker is there and every file it lists
    has the listed size and, with ``hashes``, SHA-256); else one line saying what is wrong."""
    folder = Path(folder)
    rec = read_marker(folder, stem)
    if rec is None:
        return f"{folder}: no completion marker {marker_name(stem)} (the trial was cut before its logs were closed)"
    for f in rec.get("files", []):
        p = folder / str(f.get("name"))
        try:
            size = p.stat().st_size
        except OSError:
            return f"{p} is missing (its completion marker lists it)"
        if size != f.get("bytes"):
            return f"{p} is {size} bytes; its completion marker says {f.get('bytes')}"
        if hashes and file_digest(p)[1] != f.get("sha256"):
            return f"{p} does not match the SHA-256 in its completion marker (changed after the trial)"
    return None
