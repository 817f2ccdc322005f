"""``bbw-sim export``: a trial or a whole session as one ASAM MDF 4 file or one Parquet table.

Input (read through :mod:`bbw_sim.io`, never changed):

* a **trial** folder: ``trial.csv`` + ``trial.jsonl`` (the trial log contract of
  :mod:`bbw_sim.io.triallog`);
* a **session** folder ``sub-<id>/ses-<nn>`` as ``bbw-sim session`` writes it
  (:mod:`bbw_sim.io.session`): the trials are the rows of its ``summary.csv`` (completed
  trials, in plan order); a trial folder it does not list (one cut short and set aside,
  ``.interrupted-<k>``) is left out and said so.

Output, one new file (default ``PATH/trial.<ext>`` or ``PATH/session.<ext>``; an existing
file is refused, the file appears whole or not at all: written beside it under a temporary
name, fsynced, then linked into place):

``mf4`` (ASAM MDF 4.10, asammdf; opens in asammdf's GUI and other MDF 4 tools)
  * one channel group per trial, named after the trial's folder, its master channel
    ``time`` (s) the trial time ``t_s``; every column of trial.csv is a float64 channel of
    that name with its unit (``phase`` carries a value-to-text conversion to the
    :class:`bbw_sim.phases.Phase` names; read ``raw=True`` for the logged numbers); the
    group's comment is the trial's ``trial`` event (model, situation, seed, config
    digests, ...) as JSON;
  * the trial's other events (``lead_brake``, ``abs_on``, ``stop``, ``end``, ...) twice:
    as MDF event blocks (name, time, the event as JSON in the comment, scoped to the
    trial's group) and as a text channel group ``<folder> events`` (channels ``event``
    and ``event_json``) for tools that do not show event blocks;
  * the file header: a one-line description, and as common properties the trial's
    ``trial`` event (a trial) or session.json without ``config_resolved`` (a session);
  * embedded attachments: every trial's ``trial.jsonl`` (named ``<folder>.jsonl`` in a
    session), a session's ``session.json``, ``summary.csv``, ``columns.json`` and
    ``session.jsonl``, and ``bbw_sim_export.json`` (what was exported from where, notes).

``parquet`` (pyarrow; pandas, polars and R's arrow read it)
  * one table: a session's first column ``trial`` (int32, summary.csv's trial index;
    one row group per trial), then every trial.csv column as float64 with its unit in
    the field metadata (``unit``); a column some trial lacks is null there;
  * schema metadata (UTF-8 text): ``bbw_sim.export`` (JSON: kind, source, exporter, units,
    and the notes known before the rows are read: every incomplete trial), ``bbw_sim.trials``
    (JSON list, one per trial: ``trial``, ``folder``, ``metadata`` (the ``trial`` event) and
    ``events``), and for a session the files ``session.json``, ``summary.csv`` and
    ``columns.json`` as they are on disk.

Reading back: ``asammdf.MDF(f).get("pedal_force_n", group=i, raw=True)`` (a session has one
group per trial: ``group=`` picks it; ``MDF.iter_groups()`` yields them as DataFrames), and
``pyarrow.parquet.read_table(f)`` / ``pandas.read_parquet(f)`` (README "Exporting logs").

Values are the CSV's numbers as :func:`bbw_sim.io.triallog.read_rows` parses them, bit for
bit.  Units: a session's ``columns.json`` first (what the session recorded), then the
``units`` the caller passes (``bbw_sim.trial.UNITS``; this module may not import the core),
else none and a note.  A corrupt log is a :class:`~bbw_sim.errors.LogError` naming the
file and line, and nothing is written; a torn last row or a trial without its completion
marker is exported with a note.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import math
import os
import re
from collections.abc import Callable, Iterator, Mapping
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import __version__
from ..errors import LogError, UserError
from ..io.events import log_format, read_events
from ..io.marker import check_complete
from ..io.triallog import read_rows, rows_file
from ..phases import Phase

TRIAL_CSV, TRIAL_JSONL = "trial.csv", "trial.jsonl"
SESSION_FILES = ("session.json", "summary.csv", "columns.json", "session.jsonl")  # copied into the export
TIME_COLUMN = "t_s"  # the trial time: the MDF master channel
PHASE_COLUMN = "phase"  # a Phase code: a value-to-text conversion in MDF
MDF_VERSION = "4.10"
MDF_COMPRESSION = 2  # asammdf: transposed + deflate (MDF 4.1 DZ blocks)
PARQUET_COMPRESSION = "zstd"
EXPORT_FORMAT = 1  # version of the layout described above (in bbw_sim_export.json / bbw_sim.export)
EXPORT_INFO = "bbw_sim_export.json"
_TRIAL_FOLDER = re.compile(r"trial-(\d+)-.*")


@dataclass
class Exported:
    """What :func:`export` wrote."""

    out: Path
    kind: str  # "trial" or "session"
    trials: int
    rows: int
    columns: int
    notes: list[str] = field(default_factory=list)


@dataclass
class _Trial:
    """One trial folder of the input, before its logs are read."""

    folder: Path
    index: int | None  # summary.csv's trial index (a session), else from the folder name
    columns: list[str]  # trial.csv's header
    meta: dict[str, Any]  # the ``trial`` event of trial.jsonl
    events: list[dict[str, Any]]  # its other events, in order
    jsonl: bytes  # trial.jsonl as it is on disk


@dataclass
class _TrialData:
    trial: _Trial
    rows: dict[str, Any]  # column -> float64 array

    @property
    def meta(self) -> dict[str, Any]:
        return self.trial.meta

    @property
    def events(self) -> list[dict[str, Any]]:
        return self.trial.events


@dataclass
class _Source:
    kind: str
    path: Path
    trials: list[_Trial]
    files: dict[str, bytes]  # a session's files, name -> bytes
    session: dict[str, Any]  # session.json (a session), else {}
    units: dict[str, str]
    notes: list[str]

    @property
    def columns(self) -> list[str]:
        """Every trial.csv column of the source, in order of first appearance."""
        return list(dict.fromkeys(c for t in self.trials for c in t.columns))


# ------------------------------------------------------------------ reading the input
def _header(csv_path: Path) -> list[str]:
    """trial.csv's column names (the first line), checked as read_rows checks them (a trial.parquet's
    from its schema)."""
    if csv_path.suffix == ".parquet":
        return _parquet_header(csv_path)
    try:
        with open(csv_path, "rb") as f:
            first = f.readline()
    except OSError as exc:
        raise LogError(f"cannot read {csv_path}: {exc.strerror}") from None
    try:
        text = first.decode("utf-8-sig")  # a byte-order mark before the header is not part of its first name
    except UnicodeDecodeError:
        raise LogError(f"{csv_path} line 1 is not UTF-8 text (corrupt log)") from None
    if not text.endswith("\n"):
        raise LogError(f"{csv_path} has no complete header line (corrupt or truncated log)")
    names = text.rstrip("\r\n").split(",")
    if len(set(names)) != len(names) or not all(names):
        raise LogError(f"{csv_path} line 1 is not a header of distinct column names (corrupt log)")
    if TIME_COLUMN not in names:
        raise LogError(f"{csv_path} line 1: no {TIME_COLUMN} column (not a bbw-sim trial log)")
    return names


def _trial_index(folder: Path) -> int | None:
    m = _TRIAL_FOLDER.fullmatch(folder.name)
    return int(m.group(1)) if m else None


def _read_bytes(p: Path) -> bytes:
    try:
        return p.read_bytes()
    except OSError as exc:
        raise LogError(f"cannot read {p}: {exc.strerror}") from None


def _json_file(p: Path, data: bytes) -> Any:
    try:
        return json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        line = getattr(exc, "lineno", None)
        raise LogError(f"{p}{f' line {line}' if line else ''} is not valid JSON (corrupt file)") from None


def _columns_json_units(p: Path, data: bytes) -> dict[str, str]:
    doc = _json_file(p, data)
    cols = doc.get("trial.csv", {}) if isinstance(doc, dict) else {}
    return {
        c: str(d["unit"])
        for c, d in cols.items()
        if isinstance(d, dict) and isinstance(d.get("unit"), str) and d["unit"] != "-"
    }


def _session_trials(ses: Path, summary: bytes, notes: list[str]) -> list[_Trial]:
    p = ses / "summary.csv"
    summary = summary.removeprefix(b"\xef\xbb\xbf")  # a UTF-8 byte-order mark is not part of the first column's name
    try:
        text = summary.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = summary.count(b"\n", 0, exc.start) + 1
        raise LogError(f"{p} line {line} is not UTF-8 text (corrupt log)") from None
    if text and not text.endswith("\n"):
        notes.append(f"{p} line {text.count(chr(10)) + 1}: last row cut short (its trial left out)")
        text = text[: text.rfind("\n") + 1]
    reader = csv.DictReader(io.StringIO(text))
    for col in ("trial", "folder"):
        if col not in (reader.fieldnames or []):
            raise LogError(f"{p} line 1: no {col} column (not a bbw-sim session summary)")
    trials: list[_Trial] = []
    seen: set[int] = set()
    for line, row in enumerate(reader, 2):
        name = row.get("folder") or ""
        try:
            index = int(row.get("trial") or "")
        except ValueError:
            raise LogError(f"{p} line {line}: trial {row.get('trial')!r} is not a whole number (corrupt log)") from None
        folder = ses / name
        if not name or "/" in name or name in (".", "..") or not rows_file(folder).is_file():
            raise LogError(f"{p} line {line}: its trial folder {folder} has no {TRIAL_CSV} (nor trial.parquet)")
        if not (folder / TRIAL_JSONL).is_file():
            raise LogError(f"{p} line {line}: its trial folder {folder} has no {TRIAL_JSONL}")
        if index in seen:
            raise LogError(f"{p} line {line}: trial {index} is listed twice (corrupt log)")
        seen.add(index)
        trials.append(_trial(folder, index, notes))
    listed = {t.folder.name for t in trials}
    for d in sorted(ses.iterdir()):
        if d.is_dir() and d.name.startswith("trial-") and d.name not in listed:
            notes.append(f"{d}: not in summary.csv (cut short, set aside or not finished), left out")
    if not trials:
        raise LogError(f"{p}: no completed trial to export")
    return trials


def _source(path: Path, units: Mapping[str, str]) -> _Source:
    path = Path(path)
    notes: list[str] = []
    if rows_file(path).is_file() or (path / TRIAL_JSONL).is_file():
        for name in (rows_file(path).name, TRIAL_JSONL):
            if not (path / name).is_file():
                raise LogError(
                    f"{path / name} is missing: a trial folder holds {TRIAL_CSV} (or trial.parquet) and {TRIAL_JSONL}"
                )
        found = dict(units)
        cols = path.parent / "columns.json"  # a trial inside a session: the units the session recorded
        if (path.parent / "session.json").is_file() and cols.is_file():
            found |= _columns_json_units(cols, _read_bytes(cols))
        return _Source("trial", path, [_trial(path, _trial_index(path), notes)], {}, {}, found, notes)
    if (path / "session.json").is_file():
        if not (path / "summary.csv").is_file():
            raise LogError(f"{path / 'summary.csv'} is missing: a session folder holds session.json and summary.csv")
        files = {n: _read_bytes(path / n) for n in SESSION_FILES if (path / n).is_file()}
        session = _json_file(path / "session.json", files["session.json"])
        if not isinstance(session, dict):
            raise LogError(f"{path / 'session.json'} line 1 is not a JSON object (corrupt file)")
        if session.get("status") != "complete":
            notes.append(
                f"{path}: session status {session.get('status')!r} (not complete): its completed trials are exported"
            )
        found = dict(units)
        if "columns.json" in files:
            found |= _columns_json_units(path / "columns.json", files["columns.json"])
        trials = _session_trials(path, files["summary.csv"], notes)
        return _Source("session", path, trials, files, session, found, notes)
    if not path.exists():
        raise UserError(f"{path} does not exist: export a trial folder or a session folder")
    raise UserError(
        f"{path} is neither a trial folder ({TRIAL_CSV} + {TRIAL_JSONL}) nor a session folder "
        f"(session.json + summary.csv, e.g. logs/sub-01/ses-01)"
    )


def _parquet_header(path: Path) -> list[str]:
    import pyarrow.parquet as pq

    try:
        names = list(pq.read_schema(path).names)
    except OSError as exc:
        raise LogError(f"cannot read {path}: {exc.strerror or exc}") from None
    except Exception as exc:  # pyarrow's own errors: not a whole Parquet file
        raise LogError(
            f"{path} is not a readable Parquet file (corrupt or truncated log): "
            f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
        ) from None
    if len(set(names)) != len(names) or not all(names):
        raise LogError(f"{path}: its columns are not distinct names (corrupt log)")
    if TIME_COLUMN not in names:
        raise LogError(f"{path}: no {TIME_COLUMN} column (not a bbw-sim trial log)")
    return names


def _trial(folder: Path, index: int | None, notes: list[str]) -> _Trial:
    """A trial folder's header, metadata and events (read before anything is written)."""
    jsonl_path = folder / TRIAL_JSONL
    columns = _header(rows_file(folder))
    why = check_complete(folder)  # its marker: the sizes and SHA-256 of the files as logged
    if why is not None:
        notes.append(f"{why}; exported as it is")
    jsonl = _read_bytes(jsonl_path)
    events = read_events(jsonl_path, notes)
    if not events or events[0].get("event") != "trial":
        raise LogError(f"{jsonl_path} line 1 is not the trial event (not a bbw-sim trial log)")
    log_format(events[0], jsonl_path)  # a newer log's columns may mean other things: refused, one line
    return _Trial(folder, index, columns, dict(events[0]), [dict(e) for e in events[1:]], jsonl)


def _read_trial(t: _Trial, notes: list[str]) -> _TrialData:
    csv_path = rows_file(t.folder)
    rows = read_rows(csv_path, notes)
    if list(rows) != t.columns:  # changed since its header was read
        raise LogError(f"{csv_path} line 1 changed while it was exported")
    return _TrialData(t, dict(rows))


# ------------------------------------------------------------------ the output file
def _default_out(src: _Source, ext: str) -> Path:
    return src.path / f"{src.kind}{ext}"


def _write_new(out: Path, write: Callable[[Any], None]) -> None:
    """Write ``out`` through ``write(binary file)`` under a temporary name beside it, fsync it,
    then link it into place: it never replaces a file, and appears whole or not at all."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create the folder {out.parent}: {exc.strerror}") from None
    tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
    try:
        try:
            with open(tmp, "xb") as f:
                write(f)
                f.flush()
                os.fsync(f.fileno())
        except OSError as exc:
            raise UserError(f"cannot write {out}: {exc.strerror or exc}") from None
        try:
            os.link(tmp, out)
        except FileExistsError:
            raise UserError(f"{out} already exists and is never overwritten: choose another --out") from None
        except OSError:  # a file system without hard links: refuse an existing file, then rename
            if out.exists() or out.is_symlink():
                raise UserError(f"{out} already exists and is never overwritten: choose another --out") from None
            os.replace(tmp, out)
        try:
            fd = os.open(out.parent, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError:
            pass
    finally:
        try:
            tmp.unlink()
        except FileNotFoundError:
            pass


def _info(src: _Source, fmt: str, notes: list[str]) -> dict[str, Any]:
    return {
        "format": EXPORT_FORMAT,
        "kind": src.kind,
        "source": str(src.path.resolve()),
        "as": fmt,
        "exporter": f"bbw-sim {__version__}",
        "trials": [t.folder.name for t in src.trials],
        "units": {c: src.units.get(c, "") for c in src.columns},
        "notes": notes,
    }


def _iter_trials(src: _Source, notes: list[str], bar: Any) -> Iterator[_TrialData]:
    n = len(src.trials)
    for k, t in enumerate(src.trials, 1):
        if bar is not None:
            bar.running(f"export · trial {k}/{n} · {t.folder.name}")
        data = _read_trial(t, notes)
        yield data
        if bar is not None:
            bar.finished(f"  {t.folder.name}: {len(data.rows[TIME_COLUMN])} rows")


# ------------------------------------------------------------------ MDF 4
def _prop(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v)


def _properties(d: Mapping[str, Any]) -> dict[str, Any]:
    """A dict as MDF header common properties: strings as they are, other scalars and lists as
    JSON, a dict of them as one tree (asammdf reads one level of trees back)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict) and all(not isinstance(x, (dict, list)) for x in v.values()):
            out[k] = {str(k2): _prop(v2) for k2, v2 in v.items()}
        else:
            out[k] = _prop(v)
    return out


def _phase_conversion() -> dict[str, Any]:
    conv: dict[str, Any] = {}
    for i, p in enumerate(Phase):
        conv[f"val_{i}"] = float(p.value)
        conv[f"text_{i}"] = p.name.encode()
    return conv


def _start_time(src: _Source) -> _dt.datetime:
    """The header's start: the session's start (session.json), or when trial.csv was last written
    (the trial log holds no wall-clock time)."""
    started = src.session.get("started")
    if isinstance(started, str):
        try:
            return _dt.datetime.fromisoformat(started)
        except ValueError:
            pass
    mtime = rows_file(src.path).stat().st_mtime if src.kind == "trial" else src.path.stat().st_mtime
    return _dt.datetime.fromtimestamp(mtime, _dt.UTC).astimezone()


def _describe(src: _Source, first: dict[str, Any] | None) -> str:
    if src.kind == "session":
        s = src.session
        return (
            f"bbw-sim session sub-{s.get('subject')} ses-{s.get('session')}: {len(src.trials)} trials, "
            f"protocol {s.get('protocol_name')}, seed {s.get('seed')}, status {s.get('status')}"
        )
    m = first or {}
    return f"bbw-sim trial {src.path.name}: model {m.get('model')}, {m.get('situation')}, seed {m.get('seed')}"


def _write_mf4(src: _Source, f: Any, bar: Any, notes: list[str]) -> tuple[int, int]:
    import numpy as np
    from asammdf import MDF, Signal
    from asammdf.blocks.v4_blocks import EventBlock

    mdf = MDF(version=MDF_VERSION)
    rows = 0
    first: dict[str, Any] | None = None
    phase = _phase_conversion()
    try:
        for d in _iter_trials(src, notes, bar):
            name = d.trial.folder.name
            first = first or d.meta
            t = d.rows[TIME_COLUMN]
            rows += len(t)
            signals = [
                Signal(
                    samples=v,
                    timestamps=t,
                    name=c,
                    unit=src.units.get(c, ""),
                    conversion=phase if c == PHASE_COLUMN else None,
                )
                for c, v in d.rows.items()
            ]
            group = mdf.append(signals, acq_name=name, comment=json.dumps(d.meta, allow_nan=True))
            timed = [e for e in d.events if isinstance(e.get("t_s"), (int, float)) and math.isfinite(e["t_s"])]
            if len(timed) < len(d.events):
                notes.append(
                    f"{d.trial.folder / TRIAL_JSONL}: {len(d.events) - len(timed)} event(s) without a "
                    f"time, kept in the attached {TRIAL_JSONL} only"
                )
            if timed:
                et = np.array([float(e["t_s"]) for e in timed])
                mdf.append(
                    [
                        Signal(np.array([e["event"].encode() for e in timed]), et, name="event", encoding="utf-8"),
                        Signal(
                            np.array([json.dumps(e).encode() for e in timed]), et, name="event_json", encoding="utf-8"
                        ),
                    ],
                    acq_name=f"{name} events",
                    comment=f"the events of {name} (trial.jsonl)",
                )
            for e in timed:
                ev = EventBlock(scope_0_addr=0)
                ev.name, ev.comment, ev.value, ev.scopes = str(e["event"]), json.dumps(e), float(e["t_s"]), [group]
                mdf.events.append(ev)
            # asammdf keeps only the last part of a path: a session's are named <folder>.jsonl
            mdf.attach(
                d.trial.jsonl,
                file_name=TRIAL_JSONL if src.kind == "trial" else f"{name}.jsonl",
                comment=f"{name}/{TRIAL_JSONL}: the trial's metadata and events",
                mime="application/x-ndjson",
            )
        for n, data in src.files.items():
            mdf.attach(
                data,
                file_name=n,
                comment=f"the session's {n}",
                mime="text/csv" if n.endswith(".csv") else "application/json",
            )
        mdf.attach(
            json.dumps(_info(src, "mf4", notes), indent=1).encode(),
            file_name=EXPORT_INFO,
            comment="what bbw-sim exported, from where",
            mime="application/json",
        )
        h = mdf.header
        h.description = _describe(src, first)
        meta = (
            {k: v for k, v in src.session.items() if k != "config_resolved"} if src.kind == "session" else (first or {})
        )
        h._common_properties.update(_properties(meta))  # asammdf has no public setter for other properties
        h.project = "bbw-sim"  # MDF's own properties last: they win over a key of the same name
        if src.kind == "session":
            h.subject = f"sub-{src.session.get('subject')}"  # the BIDS label (session.json: in its attachment)
        h.start_time = _start_time(src)
        if bar is not None:
            bar.running(f"export · writing {len(src.trials)} trial(s) as MDF 4")
        mdf.save(f, compression=MDF_COMPRESSION)
    finally:
        mdf.close()
    return rows, len(src.columns)


# ------------------------------------------------------------------ Parquet
def _write_parquet(src: _Source, f: Any, bar: Any, notes: list[str]) -> tuple[int, int]:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = src.columns
    session = src.kind == "session"
    fields = (
        [
            pa.field(
                "trial",
                pa.int32(),
                nullable=False,
                metadata={"unit": "", "description": "trial index in the session (summary.csv)"},
            )
        ]
        if session
        else []
    )
    fields += [pa.field(c, pa.float64(), metadata={"unit": src.units.get(c, "")}) for c in columns]
    trials = [{"trial": t.index, "folder": t.folder.name, "metadata": t.meta, "events": t.events} for t in src.trials]
    # the notes known before the rows are read (every incomplete trial is among them; a torn last row,
    # found while reading, is only in an incomplete trial): the schema's metadata is written first
    meta = {"bbw_sim.export": json.dumps(_info(src, "parquet", list(notes))), "bbw_sim.trials": json.dumps(trials)}
    for name in ("session.json", "summary.csv", "columns.json"):
        if name in src.files:
            meta[name] = src.files[name].decode("utf-8", "replace")
    rows = 0
    # floats byte-stream split and not dictionary-encoded: a third smaller and faster than the defaults here
    with pq.ParquetWriter(
        f,
        pa.schema(fields, metadata=meta),
        compression=PARQUET_COMPRESSION,
        use_dictionary=False,
        use_byte_stream_split=True,
    ) as writer:
        for d in _iter_trials(src, notes, bar):  # one row group per trial
            n = len(d.rows[TIME_COLUMN])
            rows += n
            arrays = [pa.array(np.full(n, d.trial.index, dtype=np.int32))] if session else []
            for c in columns:
                if c in d.rows:
                    arrays.append(pa.array(d.rows[c], type=pa.float64()))
                else:
                    notes.append(f"{rows_file(d.trial.folder)}: no column {c} (null in the export)")
                    arrays.append(pa.nulls(n, type=pa.float64()))
            writer.write_table(pa.Table.from_arrays(arrays, schema=writer.schema))
        if bar is not None:
            bar.running(f"export · writing {len(src.trials)} trial(s) as Parquet")
    return rows, len(columns)


#: --format name -> (file suffix, writer(source, binary file, progress bar or None, notes) -> (rows, columns))
FORMATS: dict[str, tuple[str, Callable[[_Source, Any, Any, list[str]], tuple[int, int]]]] = {
    "mf4": (".mf4", _write_mf4),
    "parquet": (".parquet", _write_parquet),
}


def export(
    path: str | Path,
    fmt: str,
    out: str | Path | None = None,
    *,
    units: Mapping[str, str] | None = None,
    progress: Callable[[int], Any] | None = None,
) -> Exported:
    """Write the trial or session folder ``path`` as one new ``fmt`` file (``out``, default
    ``PATH/trial.<ext>`` or ``PATH/session.<ext>``).  ``units``: column -> unit (the program's
    ``bbw_sim.trial.UNITS``).  ``progress(total)``, for a session: a context manager with
    ``running(text)`` and ``finished(line)`` (``bbw_sim.console.SessionProgress``)."""
    if fmt not in FORMATS:
        raise UserError(f"unknown export format {fmt!r}: choose {' or '.join(FORMATS)}")
    ext, writer = FORMATS[fmt]
    src = _source(Path(path), units or {})
    dest = Path(out) if out is not None else _default_out(src, ext)
    if dest.suffix.lower() != ext:
        raise UserError(f"--out {dest}: --format {fmt} writes a {ext} file (name it so)")
    if dest.exists() or dest.is_symlink():
        raise UserError(f"{dest} already exists and is never overwritten: choose another --out")
    notes = src.notes
    missing = [c for c in src.columns if c not in src.units]
    if missing:
        notes.append(f"no unit known for column(s) {', '.join(missing)} (exported without one)")
    result: dict[str, tuple[int, int]] = {}
    ctx = progress(len(src.trials)) if progress is not None and src.kind == "session" else nullcontext()
    with ctx as bar:
        _write_new(dest, lambda f: result.setdefault("n", writer(src, f, bar, notes)))
    rows, columns = result["n"]
    return Exported(dest, src.kind, len(src.trials), rows, columns, notes)
