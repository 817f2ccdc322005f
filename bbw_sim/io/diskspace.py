"""Is there room for a trial's logs?  Checked before a trial starts, never during it.

:func:`trial_bytes_estimate` bounds what one trial writes (its CSV at the widest
``"%.9g"`` value for every cell, its raw CAN frames, its events);
:func:`check_free_space` refuses, with one line, when the file system of the
output folder has less free space than that estimate times ``FREE_SPACE_MARGIN``.
:func:`free_space_problem` is the same test returning the line instead of raising
(for a loop that must stop cleanly rather than raise).

The environment variable ``BBW_SIM_FREE_SPACE_MARGIN`` overrides the margin
(``0`` switches the check off: the tests that fill a small disk on purpose use it).
"""

from __future__ import annotations

import math
import os
import shutil
from collections.abc import Sequence
from pathlib import Path

from ..errors import UserError

FREE_SPACE_MARGIN = 2.0  # the file system must hold this many times a trial's estimated logs
MARGIN_ENV = "BBW_SIM_FREE_SPACE_MARGIN"
BYTES_PER_VALUE = 17  # the widest "%.9g" value ("-1.23456789e-100") and its comma or newline
BYTES_PER_FRAME = 48  # one CAN frame in a BLF file before compression (object header 32 B, id/flags 8 B, data 8 B)
EVENT_BYTES = 64 * 1024  # the JSONL file (metadata, events, end) and the completion marker
MB = 1e6


def trial_bytes_estimate(
    columns: int | Sequence[str], rate_hz: float, max_trial_s: float, frames_per_s: float = 0.0
) -> int:
    """Upper estimate, in bytes, of one trial's logs: ``columns`` (a count or the names) logged at
    ``rate_hz`` for ``max_trial_s`` s, plus ``frames_per_s`` raw CAN frames (0 in simulated time)."""
    n = columns if isinstance(columns, int) else len(columns)
    rows = rate_hz * max_trial_s + 1
    csv = (n * BYTES_PER_VALUE) * (rows + 1)  # + the header
    frames = frames_per_s * max_trial_s * BYTES_PER_FRAME
    total = csv + frames + EVENT_BYTES
    if not math.isfinite(total) or total < 0:
        raise ValueError(
            f"cannot estimate a trial's log size from rate {rate_hz} Hz, {max_trial_s} s, {frames_per_s} frames/s"
        )
    return int(math.ceil(total))


def margin() -> float:
    """FREE_SPACE_MARGIN, or the value of BBW_SIM_FREE_SPACE_MARGIN if set."""
    raw = os.environ.get(MARGIN_ENV)
    if raw is None or not raw.strip():
        return FREE_SPACE_MARGIN
    try:
        m = float(raw)
    except ValueError:
        m = math.nan
    if not math.isfinite(m) or m < 0:
        raise UserError(f"{MARGIN_ENV}={raw!r}: must be a number >= 0 (0 switches the free-space check off)")
    return m


def _existing(folder: Path) -> Path:
    """The folder itself or its nearest existing parent (the output folder may not exist yet)."""
    p = folder.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def free_bytes(folder: str | Path) -> int:
    """Bytes free (to this user) on the file system that holds, or will hold, ``folder``."""
    return shutil.disk_usage(_existing(Path(folder))).free


def free_space_problem(folder: str | Path, need_bytes: int) -> str | None:
    """None if the file system of ``folder`` has ``need_bytes`` times the margin free; else one line."""
    m = margin()
    if m == 0:
        return None
    want = need_bytes * m
    try:
        free = free_bytes(folder)
    except OSError as exc:
        return f"cannot see the free space for {folder}: {exc.strerror}"
    if free >= want:
        return None
    return (
        f"not enough free space for {folder}: {free / MB:.1f} MB free, a trial needs up to "
        f"{need_bytes / MB:.1f} MB (x{m:g} margin: {want / MB:.1f} MB); free some space or choose another --out"
    )


def check_free_space(folder: str | Path, need_bytes: int) -> None:
    """Raise a one-line :class:`UserError` if the file system of ``folder`` has less than
    ``need_bytes`` times the margin free (see :func:`free_space_problem`)."""
    problem = free_space_problem(folder, need_bytes)
    if problem is not None:
        raise UserError(problem)
