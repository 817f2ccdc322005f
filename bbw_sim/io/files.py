"""Small file operations every writer of the package shares: one way to write a file whole, to
append a line that survives a crash, to hash a file and to stamp a moment."""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
from pathlib import Path

from ..errors import UserError
from .triallog import DISK_FULL_ERRNOS, LogWriteError, fsync_folder


def write_atomic(path: Path, text: str) -> None:
    """``path`` holds ``text`` whole or keeps what it held: written beside it, synced, renamed over it,
    its folder synced.  A full disk is a :class:`LogWriteError`; any other failure one UserError line."""
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        if exc.errno in DISK_FULL_ERRNOS:
            raise LogWriteError(path, exc) from None
        raise UserError(f"cannot write {path}: {exc.strerror}") from None
    fsync_folder(path.parent)


def append_synced(path: Path, text: str) -> None:
    """``text`` appended to ``path`` and synced before this returns."""
    try:
        with open(path, "a", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        if exc.errno in DISK_FULL_ERRNOS:
            raise LogWriteError(path, exc) from None
        raise UserError(f"cannot write {path}: {exc.strerror}") from None


def sha256_file(path: Path) -> str:
    """The SHA-256 of a file's bytes, as hex."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def now_iso() -> str:
    """This moment in local time with its UTC offset, to the second (ISO 8601)."""
    return _dt.datetime.now(_dt.timezone.utc).astimezone().isoformat(timespec="seconds")
