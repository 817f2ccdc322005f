"""The trial log: a contract that users and other tools read (README: "The trial log").

Two files per trial, side by side:

* ``<stem>.csv``   one row per control tick (1 ms), a header row, SI units;
  the columns are the fields of :class:`bbw_sim.trial.LogRow`, in that order; booleans are 0/1; a value
  the simulator cannot know in a given set-up (e.g. the CNS command of a real
  subject) is ``nan``.
* ``<stem>.jsonl`` the trial's metadata and events, one JSON object per line,
  in time order: first ``{"event": "trial", ...}`` (model, situation, road,
  seed, ...), then ``lead_brake``, ``abs_on``, ``abs_off``, ``collision``,
  ``stop``, ... and last ``{"event": "end", ...}`` with the outcome.

Rows are written as they come and flushed at least every
``FLUSH_PERIOD_ROWS`` rows (100 ms of trial time), so a crash loses at most
that much.  Numbers are written with ``VALUE_FORMAT`` (9 significant digits:
0.01 mm in 10 km, 0.1 Pa in 10 MPa), so the same trial gives the same bytes.
Nothing is ever overwritten.  Closing a file flushes it, fsyncs it and fsyncs
its folder, so a closed trial is on disk whatever happens next.

:class:`RowFile` and :class:`EventFile` are the two halves, each usable alone
(the real-time writer switches them between trials independently);
:class:`TrialLogWriter` is both together.  This module knows no column names:
the caller passes them.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path
from typing import Any, Iterable, Sequence

from ..errors import LogError, UserError

FLUSH_PERIOD_ROWS = 100
VALUE_FORMAT = "%.9g"


def _open_new(path: Path) -> Any:
    if path.exists():
        raise UserError(f"{path} already exists; logs are never overwritten: choose another --out")
    try:
        return open(path, "x", newline="" if path.suffix == ".csv" else None, encoding="utf-8")
    except OSError as exc:
        raise UserError(f"cannot write logs in {path.parent}: {exc.strerror}") from None


def _make_folder(folder: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create output folder {folder}: {exc.strerror}") from None


def fsync_folder(folder: Path) -> None:
    """fsync a folder, so that the names of the files in it are on disk too."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _close_synced(f: Any) -> None:
    if f.closed:
        return
    f.flush()
    try:
        os.fsync(f.fileno())
    finally:
        f.close()


class RowFile:
    """``<stem>.csv`` in ``folder``: a header of ``columns``, then one row per call."""

    def __init__(self, folder: str | Path, columns: Sequence[str], stem: str = "trial") -> None:
        self.folder = Path(folder)
        _make_folder(self.folder)
        self.path = self.folder / f"{stem}.csv"
        self._f = _open_new(self.path)
        self._f.write(",".join(columns) + "\n")
        self._fmt = VALUE_FORMAT.__mod__
        self._pending = 0
        self.rows = 0

    def row(self, values: Sequence[float | int | bool]) -> None:
        self._f.write(",".join(map(self._fmt, values)) + "\n")
        self.rows += 1
        self._pending += 1
        if self._pending >= FLUSH_PERIOD_ROWS:
            self._f.flush()
            self._pending = 0

    def flush(self) -> None:
        self._f.flush()
        self._pending = 0

    def close(self) -> None:
        _close_synced(self._f)
        fsync_folder(self.folder)


class EventFile:
    """``<stem>.jsonl`` in ``folder``: one JSON object per event, flushed as it comes."""

    def __init__(self, folder: str | Path, stem: str = "trial") -> None:
        self.folder = Path(folder)
        _make_folder(self.folder)
        self.path = self.folder / f"{stem}.jsonl"
        self._f = _open_new(self.path)

    def event(self, name: str, **fields: Any) -> None:
        rec = {"event": name, **{k: _jsonable(v) for k, v in fields.items()}}
        self._f.write(json.dumps(rec, sort_keys=False, allow_nan=False) + "\n")
        self._f.flush()

    def close(self) -> None:
        _close_synced(self._f)
        fsync_folder(self.folder)


class TrialLogWriter:
    """Writes ``<stem>.csv`` and ``<stem>.jsonl`` in ``folder``; never overwrites."""

    def __init__(self, folder: str | Path, columns: Sequence[str], stem: str = "trial") -> None:
        self.folder = Path(folder)
        for p in (self.folder / f"{stem}.csv", self.folder / f"{stem}.jsonl"):
            if p.exists():
                raise UserError(f"{p} already exists; logs are never overwritten: choose another --out")
        self._rows = RowFile(folder, columns, stem)
        try:
            self._events = EventFile(folder, stem)
        except UserError:
            self._rows.close()
            raise
        self.csv_path = self._rows.path
        self.events_path = self._events.path
        self.row = self._rows.row
        self.event = self._events.event
        self.flush = self._rows.flush

    @property
    def rows(self) -> int:
        return self._rows.rows

    def close(self) -> None:
        self._rows.close()
        self._events.close()

    def __enter__(self) -> "TrialLogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item"):  # numpy scalar
        return v.item()
    return v


# ------------------------------------------------------------------ reading
def read_events(path: str | Path) -> list[dict[str, Any]]:
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise LogError(f"cannot read {p}: {exc.strerror}") from None
    out = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            raise LogError(f"{p} line {i} is not valid JSON (corrupt or truncated log)") from None
    return out


def read_rows(path: str | Path) -> dict[str, "Any"]:
    """Read a trial CSV into a dict of numpy arrays, one per column."""
    import numpy as np

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise LogError(f"cannot read {p}: {exc.strerror}") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise LogError(f"{p} is empty (corrupt or truncated log)") from None
    rows = list(reader)
    if rows and len(rows[-1]) != len(header):
        rows = rows[:-1]  # a row cut by a crash
    try:
        data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    except ValueError:
        raise LogError(f"{p} has rows that are not numbers of {len(header)} columns (corrupt log)") from None
    return {name: data[:, i] for i, name in enumerate(header)}
