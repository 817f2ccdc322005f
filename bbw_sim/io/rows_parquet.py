"""The Parquet row file, ``<stem>.parquet`` (since bbw-sim 0.5): the rows as float64 columns with their
units, kept in memory while the trial runs and written whole when it ends -- exact, and about twenty times
cheaper to write and read than the CSV; for simulated trials and studies -- and its reader."""

from __future__ import annotations

import hashlib
import math
from collections.abc import Collection, Sequence
from pathlib import Path
from typing import Any

from ..errors import LogError, UserError
from .events import LOG_FORMAT
from .files import LogWriteError, fsync_folder, make_folder, write_buffer, write_new_synced

#: How trial.parquet is written: byte-stream-split columns without dictionaries, then lz4: smaller and
#: several times faster to write than pyarrow's defaults, nearly as small as zstd and faster (see the
#: docs' benchmarks).  No column statistics: no reader of ours uses them.
PARQUET_OPTIONS = {
    "compression": "lz4",
    "use_dictionary": False,
    "column_encoding": "BYTE_STREAM_SPLIT",
    "write_statistics": False,
}
#: A trial's Parquet file is at most this times its raw float64 values plus this many bytes (lz4 grows
#: incompressible data by at most 0.4 % plus 16 B a block; the schema, units and footer are < 16 kB)
PARQUET_BOUND_RATIO, PARQUET_BOUND_EXTRA_BYTES = 1.01, 256 * 1024


class ParquetRowFile:
    """``<stem>.parquet`` in ``folder``: :class:`~bbw_sim.io.rows_csv.CsvRowFile`'s interface, the rows
    kept in memory and written as one table (float64 columns, units in the field metadata) when it is
    closed, then fsynced.  A trial cut before that leaves no rows file at all (and no completion marker):
    for simulated trials, which a resume runs again.  ``exact`` is not needed: every column is exact."""

    suffix = ".parquet"
    format = "parquet"  # the format's name (--log-format, study.json's row_format)
    exact = True  # every value reads back as the float64 written
    #: the rows are held in memory and the file written whole by :meth:`close`, which can so run in
    #: another thread (while the next trial runs: bbw_sim.io.background.InOrder)
    whole_at_close = True
    #: B, a cell on average: 890 000 B for 15 603 rows x 26 columns (lz4, emergency-wet, the default
    #: config); the study's disk estimate (bbw_sim.study.disk)
    typical_bytes_per_value = 2.2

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
        fields = [
            pa.field(c, pa.float64(), nullable=False, metadata={"unit": self.units.get(c, "")}) for c in self.columns
        ]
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
                write_new_synced(self.path, "xb", lambda f: f.write(encoded), drop_cache=True)
        except OSError as exc:
            self.failed = LogWriteError(self.path, exc)
            raise self.failed from None
        self.digest = digest
        fsync_folder(self.folder)

    def abandon(self) -> None:
        self._blocks, self._single = [], []

    @staticmethod
    def read(p: Path, said: list[str], columns: Sequence[str] | None = None) -> dict[str, Any]:
        """The columns of the Parquet file ``p`` (only ``columns``, where it has them), as
        :func:`bbw_sim.io.triallog.read_rows` returns them; nothing is dropped (``said`` stays as it is):
        a file cut short is not a Parquet file."""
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
            raise LogError(
                f"{p} is not a readable Parquet file (corrupt or truncated log): "
                f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
            ) from None
        names = table.column_names
        if len(set(names)) != len(names) or not all(names):
            raise LogError(f"{p}: its columns are not distinct names (corrupt log)")
        out = {}
        for name in names:
            try:
                out[name] = _float_column(table.column(name))
            except (TypeError, ValueError, NotImplementedError, ArithmeticError):
                raise LogError(f"{p}: column {name} is not numbers (corrupt log)") from None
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
