"""The event file, ``<stem>.jsonl``: the trial's metadata and events, one JSON object per line, in time
order -- first ``{"event": "trial", ...}`` (model, situation, road, seed, ..., and ``log_format``, the
version of the trial log's contract), then ``lead_brake``, ``abs_on``, ``abs_off``, ``collision``,
``stop``, ... and last ``{"event": "end", ...}`` with the outcome -- written and flushed as they come,
and its reader."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from ..errors import LogError
from .files import LogWriteError, abandon_file, close_log_file, cut_tail, make_folder, open_new, read_text

#: Version of the trial log's contract (columns, their meaning, the ``trial`` event), which the writers put
#: in the ``trial`` event as ``log_format``.  1: bbw-sim 0.3 and older (no field).  2 (bbw-sim 0.4): the
#: ``enabled`` column, ``pedal_stroke_m`` written exactly, the resolved config in the ``trial`` event.
LOG_FORMAT = 2


class EventFile:
    """``<stem>.jsonl`` in ``folder``: one JSON object per event, flushed as it comes.

    After a failed write nothing more is written (a later line would be glued to a torn one)."""

    def __init__(self, folder: str | Path, stem: str = "trial") -> None:
        self.folder = Path(folder)
        make_folder(self.folder)
        self.path = self.folder / f"{stem}.jsonl"
        self._f = open_new(self.path)
        self.failed: LogWriteError | None = None

    def event(self, name: str, **fields: Any) -> None:
        if self.failed is not None:
            raise self.failed
        rec = {"event": name, **{k: _jsonable(v) for k, v in fields.items()}}
        line = json.dumps(rec, sort_keys=False, allow_nan=False) + "\n"
        try:
            self._f.write(line)
            self._f.flush()
        except OSError as exc:
            self.failed = LogWriteError(self.path, exc)
            abandon_file(self._f)
            raise self.failed from None

    def close(self) -> None:
        close_log_file(self)

    def abandon(self) -> None:
        abandon_file(self._f)


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item"):  # numpy scalar
        return v.item()
    return v


class Events(list):
    """What :func:`read_events` returns: a list of event dicts, and ``notes`` as in
    :class:`~bbw_sim.io.triallog.Rows`."""

    notes: list[str]


def log_format(trial_event: dict[str, Any], path: str | Path) -> int:
    """The log format of a trial whose ``trial`` event (line 1 of ``path``) this is; a log of a newer
    format than this version reads is a LogError naming the file (its columns may mean something else)."""
    fmt = trial_event.get("log_format", 1)
    if not isinstance(fmt, int) or isinstance(fmt, bool) or fmt < 1:
        raise LogError(f"{path} line 1: log_format {fmt!r} is not a format version")
    if fmt > LOG_FORMAT:
        raise LogError(
            f"{path} line 1: log format {fmt} is newer than this bbw-sim reads (up to {LOG_FORMAT}): "
            f"use the version that wrote it ({trial_event.get('bbw_sim_version', '?')}) or a newer one"
        )
    return fmt


def refuse_newer(jsonl: Path) -> None:
    """:func:`log_format` of the trial event on the first line of ``jsonl``, if there is one."""
    try:
        with open(jsonl, "rb") as f:
            first = json.loads(f.readline().decode("utf-8-sig"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return  # no such file, or not readable: read_events says what is wrong with it
    if isinstance(first, dict) and first.get("event") == "trial":
        log_format(first, jsonl)


def read_events(path: str | Path, notes: list[str] | None = None) -> Events:
    """Read a trial JSONL file into a list of dicts.  A torn last line (cut by a crash) is dropped
    and said so in ``notes`` (if given) and in the result's ``notes``."""
    p = Path(path)
    said: list[str] = []
    text = cut_tail(read_text(p), p, said, "event")
    out = Events()
    for i, line in enumerate(text.split("\n"), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            raise LogError(f"{p} line {i} is not valid JSON (corrupt log)") from None
        if not isinstance(rec, dict):
            raise LogError(f"{p} line {i} is not a JSON object (corrupt log)")
        out.append(rec)
    out.notes = said
    if notes is not None:
        notes.extend(said)
    return out
