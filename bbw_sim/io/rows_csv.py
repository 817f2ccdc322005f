"""The CSV row file, ``<stem>.csv``: a header of the column names, then one row per control tick,
written as it comes (flushed at least every ``FLUSH_PERIOD_ROWS`` rows, 100 ms of trial time, so a crash
loses at most that much), and its reader.

Numbers are written with ``VALUE_FORMAT`` (9 significant digits: 0.01 mm in 10 km, 0.1 Pa in 10 MPa),
so the same trial gives the same bytes; the columns the caller names ``exact`` (the inputs a replay
feeds back into the core) with ``EXACT_FORMAT``, which reads back as the very same float64.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

from ..errors import LogError
from .files import LogWriteError, abandon_file, close_log_file, cut_tail, make_folder, open_new, read_text

FLUSH_PERIOD_ROWS = 100  # rows: flushed at least this often (100 ms of trial time)
VALUE_FORMAT = "%.9g"
EXACT_FORMAT = "%.17g"  # 17 significant digits: every float64 reads back bit for bit (IEEE 754 round trip)
# the characters "%.9g" writes (digits, sign, point, exponent, nan, inf), the comma and the newline
_CSV_CHARS = "0123456789+-.eEnaif,\n"
_NOT_CSV = str.maketrans("", "", _CSV_CHARS)


class CsvRowFile:
    """``<stem>.csv`` in ``folder``: a header of ``columns``, then one row per call.  ``units`` are not
    written (a CSV has no place for them).  What the rest of the program asks of a row format is in
    the class attributes (the same in :class:`~bbw_sim.io.rows_parquet.ParquetRowFile`)."""

    suffix = ".csv"
    format = "csv"  # the format's name (--log-format, study.json's row_format)
    #: every value reads back as the float64 written: no (9 digits; only the ``exact`` columns are)
    exact = False
    #: the rows are held in memory and the file written whole by :meth:`close`, which can so run in
    #: another thread: no, rows are on disk as they come (and a session reads them back from there)
    whole_at_close = False
    #: B, a cell with its comma, on average: 3 250 858 B for 14 839 rows x 26 columns (emergency-wet,
    #: the default config); the study's disk estimate (bbw_sim.study.disk)
    typical_bytes_per_value = 8.5
    digest = None  # (bytes, SHA-256) of the file as written: not known (the marker hashes the file on disk)

    def __init__(
        self,
        folder: str | Path,
        columns: Sequence[str],
        stem: str = "trial",
        exact: Collection[str] = (),
        units: dict[str, str] | None = None,
    ) -> None:
        self.folder = Path(folder)
        make_folder(self.folder)
        self.path = self.folder / f"{stem}{self.suffix}"
        self._f = open_new(self.path)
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
        abandon_file(self._f)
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
            chunk = values[i : i + FLUSH_PERIOD_ROWS]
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
        close_log_file(self)

    def abandon(self) -> None:
        """Close after an error elsewhere: no further write is tried (what is on disk stays)."""
        abandon_file(self._f)

    @staticmethod
    def read(p: Path, said: list[str], columns: Sequence[str] | None = None) -> dict[str, Any]:
        """The columns of the CSV ``p`` (all of them, whatever ``columns`` says), as
        :func:`bbw_sim.io.triallog.read_rows` returns them; what a crash cut off is dropped and said
        in ``said``."""
        import numpy as np

        text = read_text(p)
        if not text:
            raise LogError(f"{p} is empty (corrupt or truncated log)")
        nl = text.find("\n")
        if nl < 0:
            raise LogError(f"{p} has no complete header line (corrupt or truncated log)")
        header = text[:nl].split(",")
        n = len(header)
        if len(set(header)) != n or not all(header):
            raise LogError(f"{p} line 1 is not a header of distinct column names (corrupt log)")
        body = cut_tail(text[nl + 1 :], p, said, "row")
        lines = body.split("\n")[:-1] if body else []
        if body.translate(_NOT_CSV) or any(line.count(",") != n - 1 for line in lines):
            _raise_bad_line(p, lines, n)
        try:
            flat = np.array(body.replace("\n", ",").split(",")[:-1] if body else [], dtype=float)
        except ValueError:
            _raise_bad_line(p, lines, n)
        data = flat.reshape(len(lines), n)
        return {name: data[:, i] for i, name in enumerate(header)}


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
