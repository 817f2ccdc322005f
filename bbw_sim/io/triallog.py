"""The trial log: a contract that users and other tools read (README: "The trial log").

Files per trial, side by side:

* ``<stem>.csv``   one row per control tick (1 ms), a header row, SI units;
  the columns are the fields of :class:`bbw_sim.trial.LogRow`, in that order; booleans are 0/1; a value
  the simulator cannot know in a given set-up (e.g. the CNS command of a real
  subject) is ``nan``.
* ``<stem>.jsonl`` the trial's metadata and events, one JSON object per line,
  in time order: first ``{"event": "trial", ...}`` (model, situation, road,
  seed, ...), then ``lead_brake``, ``abs_on``, ``abs_off``, ``collision``,
  ``stop``, ... and last ``{"event": "end", ...}`` with the outcome.
* ``<stem>.complete.json`` the completion marker (:func:`write_marker`), written
  last, once every other file of the trial is flushed, fsynced and closed: the
  names, byte sizes and SHA-256 of the trial's files and its row count.  A trial
  folder without it is incomplete (cut by a crash, a full disk or a write error);
  :func:`check_complete` says whether a folder is complete.

Rows are written as they come and flushed at least every
``FLUSH_PERIOD_ROWS`` rows (100 ms of trial time), so a crash loses at most
that much.  Numbers are written with ``VALUE_FORMAT`` (9 significant digits:
0.01 mm in 10 km, 0.1 Pa in 10 MPa), so the same trial gives the same bytes;
the columns the caller names ``exact`` (the inputs a replay feeds back into the
core) with ``EXACT_FORMAT``, which reads back as the very same float64.
Nothing is ever overwritten.  Closing a file flushes it, fsyncs it and fsyncs
its folder, so a closed trial is on disk whatever happens next.  A write that
fails (a full disk, an I/O error) raises :class:`LogWriteError`, which names
the file; what was written before stays readable.

:class:`RowFile` and :class:`EventFile` are the two halves, each usable alone
(the real-time writer switches them between trials independently);
:class:`TrialLogWriter` is both together.  This module knows no column names:
the caller passes them.

The readers (:func:`read_rows`, :func:`read_events`) drop what a crash cut off
at the end of a file -- a last line without its newline -- and say so (in
``notes`` and in the returned object's ``notes``); anything else that is not
what the writer writes is a :class:`~bbw_sim.errors.LogError` naming the file
and the line, never a wrong value.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import math
import mmap
import os
import threading
from pathlib import Path
from typing import Any, Callable, Collection, Iterable, Sequence

from ..errors import LogError, UserError

FLUSH_PERIOD_ROWS = 100
#: Version of the trial log's contract (columns, their meaning, the ``trial`` event), which the writers put
#: in the ``trial`` event as ``log_format``.  1: bbw-sim 0.3 and older (no field).  2 (bbw-sim 0.4): the
#: ``enabled`` column, ``pedal_stroke_m`` written exactly, the resolved config in the ``trial`` event.
LOG_FORMAT = 2
#: How a trial's rows are stored: "csv" (text, <stem>.csv, written row by row as the trial runs) or
#: "parquet" (<stem>.parquet since bbw-sim 0.5, float64 columns with their units, written whole when the
#: trial ends: exact, and about twenty times cheaper to write and read; for studies).  Both are log format 2.
ROW_FORMATS = ("csv", "parquet")
ROW_SUFFIX = {"csv": ".csv", "parquet": ".parquet"}
#: How trial.parquet is written: byte-stream-split columns without dictionaries, then lz4: smaller and
#: several times faster to write than pyarrow's defaults, nearly as small as zstd and faster (see the
#: docs' benchmarks).  No column statistics: no reader of ours uses them.
PARQUET_OPTIONS = {"compression": "lz4", "use_dictionary": False, "column_encoding": "BYTE_STREAM_SPLIT",
                   "write_statistics": False}
#: A trial's Parquet file is at most this times its raw float64 values plus this many bytes (lz4 grows
#: incompressible data by at most 0.4 % plus 16 B a block; the schema, units and footer are < 16 kB)
PARQUET_BOUND_RATIO, PARQUET_BOUND_EXTRA_BYTES = 1.01, 256 * 1024
VALUE_FORMAT = "%.9g"
EXACT_FORMAT = "%.17g"  # 17 significant digits: every float64 reads back bit for bit (IEEE 754 round trip)
MARKER_SUFFIX = ".complete.json"  # <stem>.complete.json: the completion marker
MARKER_FORMAT = 1  # version of the marker's layout
HASH_CHUNK_BYTES = 1 << 20  # files are hashed in chunks of this size (the real-time writer beats between them)
DISK_FULL_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT})
# the characters "%.9g" writes (digits, sign, point, exponent, nan, inf), the comma and the newline
_CSV_CHARS = "0123456789+-.eEnaif,\n"
_NOT_CSV = str.maketrans("", "", _CSV_CHARS)
#: The UTF-8 byte-order mark some tools write at the start of a text file; the readers skip it
_BOM = b"\xef\xbb\xbf"


class LogWriteError(LogError):
    """A log file could not be written (a full disk, an I/O error): names the file."""

    def __init__(self, path: str | Path, exc: OSError) -> None:
        self.path = str(path)
        self.errno = exc.errno
        self.strerror = exc.strerror or str(exc)
        if self.disk_full:
            text = f"disk full writing {self.path}"
        else:
            text = f"cannot write {self.path}: {self.strerror}"
        super().__init__(text)

    @property
    def disk_full(self) -> bool:
        return self.errno in DISK_FULL_ERRNOS


def marker_name(stem: str = "trial") -> str:
    return f"{stem}{MARKER_SUFFIX}"


def _open_new(path: Path) -> Any:
    if path.exists():
        raise UserError(f"{path} already exists; logs are never overwritten: choose another --out")
    try:
        return open(path, "x", newline="" if path.suffix == ".csv" else None, encoding="utf-8")
    except OSError as exc:
        if exc.errno in DISK_FULL_ERRNOS:
            raise LogWriteError(path, exc) from None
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
        pass  # some file systems cannot fsync a folder (EINVAL); the files themselves are synced
    finally:
        os.close(fd)


def _close_synced(f: Any, path: Path) -> None:
    """Flush, fsync and close ``f``; closed even when that fails (then :class:`LogWriteError`)."""
    if f.closed:
        return
    try:
        f.flush()
        os.fsync(f.fileno())
    except OSError as exc:
        try:
            f.close()  # closes the descriptor even though the buffer could not be written
        except OSError:
            pass
        raise LogWriteError(path, exc) from None
    try:
        f.close()
    except OSError as exc:
        raise LogWriteError(path, exc) from None


def _write_new_synced(path: Path, mode: str, write: Callable[[Any], object], drop_cache: bool = False) -> None:
    """Create ``path`` (``mode`` "x" or "xb"), ``write`` it, flush and fsync it; an OSError leaves the file
    abandoned (closed without another write) and propagates.  ``drop_cache``: once it is on the disk, the
    file's pages leave the page cache (see :func:`_drop_cached`)."""
    with open(path, mode, encoding=None if "b" in mode else "utf-8") as f:
        try:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        except OSError:
            _abandon(f)
            raise
        if drop_cache:
            _drop_cached(f.fileno())


def _drop_cached(fd: int) -> None:
    """Tell the kernel that the (fsynced, so clean) pages of ``fd`` are not needed again soon
    (``POSIX_FADV_DONTNEED``): a study writes about 1.3 GB of trial logs that nothing reads back while it
    runs; kept, they would push other files out of the cache, and each new trial would be copied into
    fresh page-cache pages, which on a virtual machine cost system time the first time the guest touches
    them (far less with the pages dropped).  The pages are clean, so dropping them writes nothing and
    does not wait.  A reader later reads the file from the disk as usual.  Where the call does not
    exist, nothing."""
    if hasattr(os, "posix_fadvise"):
        with contextlib.suppress(OSError):
            os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)


_write_buffers = threading.local()  # one buffer per thread, kept: fresh memory costs page faults


def write_buffer(size: int) -> mmap.mmap:
    """A buffer (anonymous mmap) of at least ``size`` bytes, this thread's own and reused, to encode a
    file into before it is written: what is in it is overwritten by the next use in this thread."""
    buf = getattr(_write_buffers, "buf", None)  # (closed only here, with no view of it left)
    if buf is None or len(buf) < size:
        if buf is not None:
            buf.close()
        buf = mmap.mmap(-1, max(size, 1 << 20))
        _write_buffers.buf = buf
    return buf


def _abandon(f: Any) -> None:
    """Close ``f`` after a failed write, without another try at what is in its buffer."""
    if f is None or f.closed:
        return
    try:
        os.close(f.fileno())  # the descriptor first: the buffer's close-time flush then fails harmlessly
    except OSError:
        pass
    try:
        f.close()
    except (OSError, ValueError):
        pass


def _close_log_file(f: "RowFile | EventFile") -> None:  # (ParquetRowFile closes itself)
    """Flush, fsync and close one log file, then fsync its folder; after a failed write only
    abandon it (what is on disk stays, nothing more is tried)."""
    if f.failed is not None:
        _abandon(f._f)
        return
    try:
        _close_synced(f._f, f.path)
    except LogWriteError as exc:
        f.failed = exc
        raise
    fsync_folder(f.folder)


class RowFile:
    """``<stem>.csv`` in ``folder``: a header of ``columns``, then one row per call."""

    def __init__(self, folder: str | Path, columns: Sequence[str], stem: str = "trial",
                 exact: Collection[str] = ()) -> None:
        self.folder = Path(folder)
        _make_folder(self.folder)
        self.path = self.folder / f"{stem}.csv"
        self._f = _open_new(self.path)
        # one printf line for the whole row: VALUE_FORMAT, EXACT_FORMAT for the ``exact`` columns
        self._line = ",".join(EXACT_FORMAT if c in exact else VALUE_FORMAT for c in columns) + "\n"
        self._pending = 0
        self.rows = 0
        self.failed: LogWriteError | None = None
        self._write(",".join(columns) + "\n")

    def _write(self, text: str) -> None:
        try:
            self._f.write(text)
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        self.failed = LogWriteError(self.path, exc)
        _abandon(self._f)
        raise self.failed from None

    def row(self, values: Sequence[float | int | bool]) -> None:
        try:
            self._f.write(self._line % tuple(values))
            self.rows += 1
            self._pending += 1
            if self._pending >= FLUSH_PERIOD_ROWS:
                self._f.flush()
                self._pending = 0
        except OSError as exc:
            self._fail(exc)

    def block(self, rows: Any) -> None:
        """Many rows at once (an array, rows x columns, or a sequence of rows), written and flushed
        ``FLUSH_PERIOD_ROWS`` at a time, as :meth:`row` would write them one by one."""
        values = rows.tolist() if hasattr(rows, "tolist") else [tuple(r) for r in rows]
        line = self._line
        for i in range(0, len(values), FLUSH_PERIOD_ROWS):
            chunk = values[i:i + FLUSH_PERIOD_ROWS]
            try:
                self._f.write("".join([line % tuple(r) for r in chunk]))
                self._f.flush()
            except OSError as exc:
                self._fail(exc)
            self.rows += len(chunk)
        self._pending = 0

    def flush(self) -> None:
        try:
            self._f.flush()
        except OSError as exc:
            self._fail(exc)
        self._pending = 0

    def close(self) -> None:
        _close_log_file(self)

    def abandon(self) -> None:
        """Close after an error elsewhere: no further write is tried (what is on disk stays)."""
        _abandon(self._f)


class ParquetRowFile:
    """``<stem>.parquet`` in ``folder``: :class:`RowFile`'s interface, the rows kept in memory and written
    as one table (float64 columns, units in the field metadata) when it is closed, then fsynced.  A trial
    cut before that leaves no rows file at all (and no completion marker): for simulated trials, which
    a resume runs again."""

    def __init__(self, folder: str | Path, columns: Sequence[str], stem: str = "trial",
                 units: dict[str, str] | None = None) -> None:
        self.folder = Path(folder)
        _make_folder(self.folder)
        self.path = self.folder / f"{stem}.parquet"
        if self.path.exists():
            raise UserError(f"{self.path} already exists; logs are never overwritten: choose another --out")
        self.columns = tuple(columns)
        self.units = dict(units or {})
        self._blocks: list[Any] = []
        self._single: list[Sequence[float]] = []
        self.rows = 0
        self.failed: LogWriteError | None = None
        self.digest: tuple[int, str] | None = None  # (bytes, SHA-256) of the file once written

    def row(self, values: Sequence[float | int | bool]) -> None:
        self._single.append(tuple(values))
        self.rows += 1

    def block(self, rows: Any) -> None:
        import numpy as np

        self._flush_single()
        a = np.asarray(rows, dtype=float).reshape(-1, len(self.columns))  # a view when already that shape
        self._blocks.append(a)
        self.rows += len(a)

    def _flush_single(self) -> None:
        import numpy as np

        if self._single:
            self._blocks.append(np.asarray(self._single, dtype=float).reshape(-1, len(self.columns)))
            self._single = []

    def flush(self) -> None:
        pass  # nothing is on disk before close

    def close(self) -> None:
        import numpy as np
        import pyarrow as pa
        import pyarrow.parquet as pq

        if self.failed is not None:
            return
        self._flush_single()
        if len(self._blocks) == 1:  # a whole trial in one block (as a compiled trial hands it over): no copy
            data = self._blocks[0]
        else:
            data = np.concatenate(self._blocks) if self._blocks else np.zeros((0, len(self.columns)))
        # required (not nullable) columns: a NaN is a value, never a null, and a column without nulls needs no
        # definition levels (less to encode)
        fields = [pa.field(c, pa.float64(), nullable=False, metadata={"unit": self.units.get(c, "")})
                  for c in self.columns]
        schema = pa.schema(fields, metadata={"bbw_sim_log_format": str(LOG_FORMAT)})
        # each column contiguous (a compiled trial's columns already are: no copy) and handed over as its
        # buffer, without a copy; pa.array would import pandas, 0.35 s a process
        cols = [np.ascontiguousarray(data[:, j]) for j in range(len(self.columns))]
        arrays = [pa.Array.from_buffers(pa.float64(), len(data), [None, pa.py_buffer(c)]) for c in cols]
        table = pa.Table.from_arrays(arrays, schema=schema)
        # encoded straight into this thread's buffer (no growing, no copy, no fresh memory) and written from
        # there; the bound: the raw values, lz4's worst case and the metadata
        buf = write_buffer(int(data.size * data.itemsize * PARQUET_BOUND_RATIO) + PARQUET_BOUND_EXTRA_BYTES)
        target = pa.py_buffer(buf)
        sink = pa.FixedSizeBufferWriter(target)
        try:
            pq.write_table(table, sink, **PARQUET_OPTIONS)
            n = sink.tell()
        finally:
            sink.close()
            del sink, target  # the buffer's export ends here (the next trial may grow it)
        # (written past the page cache with O_DIRECT, each such write stalled a real-time loop running beside
        # it by several ms: not done; the pages are dropped from the cache once fsynced instead)
        try:
            with memoryview(buf) as mv, mv[:n] as encoded:
                digest = (n, hashlib.sha256(encoded).hexdigest())  # for the marker: not read back from the disk
                _write_new_synced(self.path, "xb", lambda f: f.write(encoded), drop_cache=True)
        except OSError as exc:
            self.failed = LogWriteError(self.path, exc)
            raise self.failed from None
        self.digest = digest
        fsync_folder(self.folder)

    def abandon(self) -> None:
        self._blocks, self._single = [], []


class EventFile:
    """``<stem>.jsonl`` in ``folder``: one JSON object per event, flushed as it comes.

    After a failed write nothing more is written (a later line would be glued to a torn one)."""

    def __init__(self, folder: str | Path, stem: str = "trial") -> None:
        self.folder = Path(folder)
        _make_folder(self.folder)
        self.path = self.folder / f"{stem}.jsonl"
        self._f = _open_new(self.path)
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
            _abandon(self._f)
            raise self.failed from None

    def close(self) -> None:
        _close_log_file(self)

    def abandon(self) -> None:
        _abandon(self._f)


class TrialLogWriter:
    """Writes ``<stem>.csv`` and ``<stem>.jsonl`` in ``folder``; never overwrites.

    :meth:`close` (or leaving the ``with`` block normally) closes both files synced and
    then writes the completion marker; leaving it by an exception, or :meth:`close_incomplete`,
    closes them (what was written kept, synced where possible) without one.  A failed write
    raises :class:`LogWriteError`; after it, :meth:`try_event` still tries to add an event
    (e.g. ``end``) to the JSONL file."""

    def __init__(self, folder: str | Path, columns: Sequence[str], stem: str = "trial",
                 exact: Collection[str] = (), row_format: str = "csv", units: dict[str, str] | None = None) -> None:
        self.folder = Path(folder)
        self.stem = stem
        if row_format not in ROW_FORMATS:
            raise ValueError(f"row_format {row_format!r}: one of {ROW_FORMATS}")
        for p in (*(self.folder / f"{stem}{x}" for x in ROW_SUFFIX.values()), self.folder / f"{stem}.jsonl",
                  self.folder / marker_name(stem)):
            if p.exists():
                raise UserError(f"{p} already exists; logs are never overwritten: choose another --out")
        self._rows: RowFile | ParquetRowFile = (
            RowFile(folder, columns, stem, exact) if row_format == "csv" else ParquetRowFile(folder, columns, stem, units))
        try:
            self._events = EventFile(folder, stem)
        except UserError:
            self._rows.abandon()
            raise
        self.csv_path = self._rows.path
        self.events_path = self._events.path
        self.marker_path = self.folder / marker_name(stem)
        self.row = self._rows.row
        self.row_block = self._rows.block
        self.event = self._events.event
        self.flush = self._rows.flush
        self.completed = False

    @property
    def rows(self) -> int:
        return self._rows.rows

    def try_event(self, name: str, **fields: Any) -> bool:
        """Add an event if the JSONL file can still take it; False (and no exception) if not."""
        try:
            self._events.event(name, **fields)
        except LogWriteError:
            return False
        return True

    def close(self) -> None:
        """Close both files (flushed, fsynced), then write the completion marker."""
        try:
            self._rows.close()
        finally:
            self._events.close()
        known = {self.csv_path.name: self._rows.digest} if getattr(self._rows, "digest", None) else {}
        write_marker(self.folder, self.stem, [self.csv_path.name, self.events_path.name], self.rows, digests=known)
        self.completed = True

    def close_incomplete(self) -> None:
        """Close both files without a marker (the trial is known incomplete), keeping and syncing
        what they hold where that still works (a file whose write failed is closed as it is).
        Never raises."""
        for f in (self._rows, self._events):
            try:
                f.close()
            except LogWriteError:
                pass

    def __enter__(self) -> "TrialLogWriter":
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.close_incomplete()


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item"):  # numpy scalar
        return v.item()
    return v


# ------------------------------------------------------------------ the completion marker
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


def write_marker(folder: str | Path, stem: str, files: Iterable[str], rows: int,
                 beat: Callable[[], None] | None = None, digests: dict[str, tuple[int, str]] | None = None) -> Path:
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
        _write_new_synced(path, "x", lambda f: f.write(json.dumps(rec, indent=1) + "\n"))
    except OSError as exc:
        _remove_quietly(path)  # a torn marker must not look like one
        raise LogWriteError(path, exc) from None
    fsync_folder(folder)
    return path


def write_new(path: str | Path, text: str, option: str) -> None:
    """Write ``text`` into ``path``, created now (exclusive create, ``O_EXCL``): a file that appeared
    there during the run -- after the up-front check -- is never overwritten; one line instead (the
    figures are printed above)."""
    try:
        with open(path, "x", encoding="utf-8") as f:
            f.write(text)
    except FileExistsError:
        raise UserError(f"{path} appeared during the run and is never overwritten: the figures above were "
                        f"not saved; choose another {option}") from None
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None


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


# ------------------------------------------------------------------ reading
class Rows(dict):
    """What :func:`read_rows` returns: a dict of numpy arrays, one per column, and ``notes``
    (one line each: what the reader dropped, e.g. a last row cut by a crash); ``exact``: the values
    are the computed float64 (a Parquet log), not 9-digit prints (a CSV log)."""

    notes: list[str]
    exact: bool = False


class Events(list):
    """What :func:`read_events` returns: a list of event dicts, and ``notes`` as in :class:`Rows`."""

    notes: list[str]


def _read_text(p: Path) -> str:
    """The text of a log file, each line ended by a bare newline (LF): a UTF-8 byte-order mark at its
    start is dropped and each CR LF line end (as Python's ``csv`` module and Windows tools write) read as
    one LF.  A lone CR stays: a CR LF cut after its CR is a last line without its newline
    (:func:`_cut_tail`), and a CR anywhere else is not part of a number (corrupt log)."""
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise LogError(f"cannot read {p}: {exc.strerror}") from None
    data = data.removeprefix(_BOM)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise LogError(f"{p} line {line} is not UTF-8 text (corrupt log)") from None
    return text.replace("\r\n", "\n") if "\r" in text else text


def _cut_tail(text: str, p: Path, notes: list[str], what: str) -> str:
    """``text`` without what a crash cut off at its end: trailing NUL bytes (a file system that
    extended the file but never wrote its data) and a last line without its newline."""
    kept = text.rstrip("\0")
    if len(kept) < len(text):
        notes.append(f"{p.name}: {len(text) - len(kept)} zero bytes at the end (never written before a crash), "
                     f"dropped")
    if kept and not kept.endswith("\n"):
        cut = kept.rfind("\n") + 1
        notes.append(f"{p.name}: last {what} is incomplete (cut by a crash or a full disk), dropped")
        kept = kept[:cut]
    return kept


def log_format(trial_event: dict[str, Any], path: str | Path) -> int:
    """The log format of a trial whose ``trial`` event (line 1 of ``path``) this is; a log of a newer
    format than this version reads is a LogError naming the file (its columns may mean something else)."""
    fmt = trial_event.get("log_format", 1)
    if not isinstance(fmt, int) or isinstance(fmt, bool) or fmt < 1:
        raise LogError(f"{path} line 1: log_format {fmt!r} is not a format version")
    if fmt > LOG_FORMAT:
        raise LogError(f"{path} line 1: log format {fmt} is newer than this bbw-sim reads (up to {LOG_FORMAT}): "
                       f"use the version that wrote it ({trial_event.get('bbw_sim_version', '?')}) or a newer one")
    return fmt


def _refuse_newer(jsonl: Path) -> None:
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
    text = _cut_tail(_read_text(p), p, said, "event")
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


def read_trial_events(folder: str | Path, notes: list[str] | None = None, stem: str = "trial") -> Events:
    """The events of the trial log in ``folder``, checked to be one: ``<stem>.csv`` and ``<stem>.jsonl``
    both there, line 1 the ``trial`` event, of a format this version reads (:func:`log_format`).  A
    LogError naming the file otherwise.  The readers of a whole trial (replay, its display) start here."""
    folder = Path(folder)
    csv_path, jsonl = rows_file(folder, stem), folder / f"{stem}.jsonl"
    for f in (csv_path, jsonl):
        if not f.is_file():
            raise LogError(f"{f}: missing; a trial folder holds {csv_path.name} (or {stem}.parquet) and {jsonl.name}")
    events = read_events(jsonl, notes)
    if not events or events[0].get("event") != "trial":
        raise LogError(f"{jsonl} line 1: not a trial log (its first event is not 'trial')")
    log_format(events[0], jsonl)
    return events


def rows_file(folder: str | Path, stem: str = "trial") -> Path:
    """The file holding the rows of the trial in ``folder``: ``<stem>.parquet`` if there is one, else
    ``<stem>.csv`` (which may not exist)."""
    folder = Path(folder)
    pq_path = folder / f"{stem}{ROW_SUFFIX['parquet']}"
    return pq_path if pq_path.is_file() else folder / f"{stem}{ROW_SUFFIX['csv']}"


def read_rows(path: str | Path, notes: list[str] | None = None, columns: Sequence[str] | None = None) -> Rows:
    """Read a trial's rows into a dict of numpy arrays, one per column: a CSV, or a Parquet file (a
    ``<stem>.csv`` that is not there is read from its ``<stem>.parquet`` beside it).  The result's
    ``exact`` says whether the values are the float64 the trial computed (Parquet, and the
    EXACT_COLUMNS of a CSV) or were printed with 9 digits (the other CSV columns).  ``columns``: only
    these, where the file has them (a Parquet file reads no other; a CSV is read whole).

    A last row cut by a crash (no newline at its end) is dropped and said so: a line such as
    ``"trial.csv: last row is incomplete (cut by a crash or a full disk), dropped"`` is appended to ``notes``
    (if given) and is in the result's ``notes``.  Any other row that does not hold exactly one
    number per column is a :class:`LogError` naming the file and the line.  A CSV beside the JSONL of
    a trial of a newer log format (:func:`log_format`) is a LogError too: its columns may mean other things."""
    import numpy as np

    p = Path(path)
    if p.suffix == ROW_SUFFIX["csv"] and not p.exists() and p.with_suffix(ROW_SUFFIX["parquet"]).is_file():
        p = p.with_suffix(ROW_SUFFIX["parquet"])
    _refuse_newer(p.with_suffix(".jsonl"))
    if p.suffix == ROW_SUFFIX["parquet"]:
        return _read_parquet_rows(p, columns)
    said: list[str] = []
    text = _read_text(p)
    if not text:
        raise LogError(f"{p} is empty (corrupt or truncated log)")
    nl = text.find("\n")
    if nl < 0:
        raise LogError(f"{p} has no complete header line (corrupt or truncated log)")
    header = text[:nl].split(",")
    n = len(header)
    if len(set(header)) != n or not all(header):
        raise LogError(f"{p} line 1 is not a header of distinct column names (corrupt log)")
    body = _cut_tail(text[nl + 1:], p, said, "row")
    lines = body.split("\n")[:-1] if body else []
    if body.translate(_NOT_CSV) or any(line.count(",") != n - 1 for line in lines):
        _raise_bad_line(p, lines, n)
    try:
        flat = np.array(body.replace("\n", ",").split(",")[:-1] if body else [], dtype=float)
    except ValueError:
        _raise_bad_line(p, lines, n)
    data = flat.reshape(len(lines), n)
    out = Rows({name: data[:, i] for i, name in enumerate(header)})
    out.notes = said
    out.exact = False
    if notes is not None:
        notes.extend(said)
    return out


def _read_parquet_rows(p: Path, columns: Sequence[str] | None = None) -> Rows:
    import numpy as np

    try:
        import pyarrow.parquet as pq

        with pq.ParquetFile(p) as f:  # one open for the schema and the columns (read_table takes 1.6x as long)
            if columns is not None:
                names = set(f.schema_arrow.names)
                columns = [c for c in columns if c in names]
            table = f.read(columns=columns)
    except OSError as exc:
        raise LogError(f"cannot read {p}: {exc.strerror or exc}") from None
    except Exception as exc:  # pyarrow's own errors (ArrowInvalid, ...): a file that is not a whole Parquet file
        raise LogError(f"{p} is not a readable Parquet file (corrupt or truncated log): "
                       f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None
    names = table.column_names
    if len(set(names)) != len(names) or not all(names):
        raise LogError(f"{p}: its columns are not distinct names (corrupt log)")
    out = Rows()
    for name in names:
        try:
            out[name] = _float_column(table.column(name))
        except (TypeError, ValueError, NotImplementedError, ArithmeticError):
            raise LogError(f"{p}: column {name} is not numbers (corrupt log)") from None
    out.notes = []
    out.exact = True
    return out


def _float_column(col: Any) -> Any:
    """A pyarrow column as one float64 numpy array (nulls as nan), from its buffers: pyarrow's own
    ``to_numpy`` imports pandas (0.3 s a process) to do it."""
    import numpy as np
    import pyarrow as pa

    parts = []
    for ch in col.chunks:
        if ch.type != pa.float64():
            ch = ch.cast(pa.float64())  # an integer column of a hand-made file; text raises
        if ch.null_count:
            ch = ch.fill_null(math.nan)
        parts.append(np.frombuffer(ch.buffers()[1], dtype=np.float64, count=len(ch), offset=ch.offset * 8))
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts) if parts else np.zeros(0)


def _raise_bad_line(p: Path, lines: list[str], n: int) -> None:
    for i, line in enumerate(lines, 2):
        cells = line.split(",")
        if len(cells) != n:
            raise LogError(f"{p} line {i} has {len(cells)} values, the header {n} (corrupt log)")
        for c in cells:
            if c.translate(_NOT_CSV) or not _is_number(c):
                shown = c if len(c) <= 20 else c[:17] + "..."
                raise LogError(f"{p} line {i}: {shown!r} is not a number (corrupt log)")
    raise LogError(f"{p} has rows that are not numbers of {n} columns (corrupt log)")


def _is_number(c: str) -> bool:
    try:
        float(c)
    except ValueError:
        return False
    return True
