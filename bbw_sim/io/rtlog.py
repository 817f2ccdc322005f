"""Logging from the real-time loop without doing I/O in it.

:class:`RealtimeLog` gives the 1 kHz loop three cheap calls -- ``row``,
``frame`` and ``event`` -- and a writer process that drains them to disk:

* log rows (the trial CSV of :mod:`bbw_sim.io.triallog`, same columns, same
  format) through a :class:`~bbw_sim.io.ring.ShmRing`;
* raw CAN frames, sent and received, through a second ring into a python-can
  log file (``.blf`` or ``.asc``, by suffix, via :class:`can.Logger`);
* events (rare) through a multiprocessing queue into the JSONL file.

The writer wakes every ``WRITER_PERIOD_S`` and flushes, so what the loop has
logged is on disk within 100 ms.  On close it drains everything left.

One writer serves any number of trials: :meth:`RealtimeLog.next_trial` names
the next trial's folder (through the event queue) and pushes a marker record
into each ring; the writer closes the old files (fsynced) and opens the new
ones when it meets the marker, so every row and frame lands in the folder of
the trial it belongs to, without the loop ever waiting.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import queue
import signal
import time
from pathlib import Path
from typing import Any, Sequence

from ..errors import UserError
from .ring import ShmRing
from .triallog import EventFile, RowFile

WRITER_PERIOD_S = 0.02  # s, the writer drains and flushes this often (on disk within 100 ms)
RING_SECONDS = 30.0  # s of 1 kHz rows the ring holds if the writer stalls
FRAME_RING_CAPACITY = 1 << 17  # frames (~40 s at 3 frames/ms)
FRAME_FORMAT = "dIBB8s"  # time s, arbitration id, flags (bit 0: received), dlc, data
WRITER_START_TIMEOUT_S = 20.0  # s, for the writer process to open its files
WRITER_STOP_TIMEOUT_S = 30.0  # s, for the writer to drain and close
FLAG_RX = 1
WRITER_SWITCH_TIMEOUT_S = 5.0  # s, for the next trial's folder to arrive after its marker
TRIAL_MESSAGE = "__next_trial__"  # event-queue message naming the next trial's folder
MARKER_FLAG = 0xFF  # frame-ring flags of a trial marker (a real frame has 0 or FLAG_RX)


class RealtimeLog:
    def __init__(self, folder: str | Path, columns: Sequence[str], stem: str = "trial",
                 frames_file: str | None = None, rate_hz: float = 1000.0) -> None:
        self.folder = Path(folder)
        self.columns = tuple(columns)
        self.rows = ShmRing("d" * len(self.columns), int(RING_SECONDS * rate_hz))
        self.frames = ShmRing(FRAME_FORMAT, FRAME_RING_CAPACITY) if frames_file else None
        self.trial_index = 0
        ctx = mp.get_context("spawn")
        self._events: Any = ctx.Queue()
        self._stop = ctx.Event()
        parent, child = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(
            target=_writer_main,
            args=(str(self.folder), stem, self.columns, self.rows.spec(),
                  self.frames.spec() if self.frames else None, frames_file, self._events, self._stop, child),
            name="bbw-log-writer",
            daemon=False,
        )
        self.proc.start()
        child.close()
        if not parent.poll(WRITER_START_TIMEOUT_S):
            self._kill()
            raise UserError(f"the log writer did not start within {WRITER_START_TIMEOUT_S:.0f} s")
        try:
            status = parent.recv()
        except EOFError:
            status = f"the log writer process died on start (exit code {self.proc.exitcode})"
        if status != "ok":
            self.proc.join(5)
            self._release()
            raise UserError(status)
        self.stem = stem
        self.frames_file = frames_file
        self._marker_pad = (math.nan,) * (len(self.columns) - 2)  # a marker row: (nan, trial index, nan...)

    @property
    def csv_path(self) -> Path:
        return self.folder / f"{self.stem}.csv"

    @property
    def events_path(self) -> Path:
        return self.folder / f"{self.stem}.jsonl"

    @property
    def frames_path(self) -> Path | None:
        return self.folder / self.frames_file if self.frames_file else None

    # ---------------------------------------------------------------- the loop's side (cheap)
    def row(self, values: tuple) -> None:
        self.rows.push(values)

    def frame(self, t_s: float, msg: Any, received: bool) -> None:
        if self.frames is not None:
            self.frames.push((t_s, msg.arbitration_id, FLAG_RX if received else 0, msg.dlc, bytes(msg.data)))

    def event(self, name: str, **fields: Any) -> None:
        self._events.put((name, fields))

    def next_trial(self, folder: str | Path) -> bool:
        """From now on, rows, frames and events go into ``folder`` (a new trial).  False if a
        marker could not be queued (a ring is full: the writer has stalled)."""
        self.trial_index += 1
        j = self.trial_index
        self.folder = Path(folder)
        self._events.put((TRIAL_MESSAGE, {"index": j, "folder": str(folder)}))
        ok = self.rows.push((math.nan, float(j)) + self._marker_pad)
        if self.frames is not None:
            ok = self.frames.push((math.nan, j, MARKER_FLAG, 0, b"")) and ok
        return ok

    # ---------------------------------------------------------------- end
    @property
    def dropped(self) -> int:
        return self.rows.dropped + (self.frames.dropped if self.frames else 0)

    def close(self) -> None:
        self._stop.set()
        self.proc.join(WRITER_STOP_TIMEOUT_S)
        if self.proc.is_alive():
            self._kill()
        self._release()

    def _kill(self) -> None:
        self.proc.terminate()
        self.proc.join(5)

    def _release(self) -> None:
        self.rows.close()
        if self.frames is not None:
            self.frames.close()


class _TrialFiles:
    """The writer's open files: rows, events and frames, each switched at its own marker."""

    def __init__(self, folder: str, stem: str, columns: tuple[str, ...], frames_file: str | None) -> None:
        self.stem, self.columns, self.frames_file = stem, columns, frames_file
        self.folders = {0: folder}
        self.rows = RowFile(folder, columns, stem)
        self.events = EventFile(folder, stem)
        self.canlog = self._open_frames(folder)

    def _open_frames(self, folder: str) -> Any:
        if not self.frames_file:
            return None
        import can

        return can.Logger(str(Path(folder) / self.frames_file))

    def event(self, name: str, fields: dict) -> None:
        if name == TRIAL_MESSAGE:
            self.folders[fields["index"]] = fields["folder"]
            self.events.close()
            self.events = EventFile(fields["folder"], self.stem)
            return
        self.events.event(name, **{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                   for k, v in fields.items()})

    def folder_of(self, j: int, events: Any) -> str:
        end = time.monotonic() + WRITER_SWITCH_TIMEOUT_S
        while j not in self.folders:
            try:
                name, fields = events.get(timeout=max(0.0, end - time.monotonic()))
            except queue.Empty:
                raise RuntimeError(f"trial {j}'s folder never arrived") from None
            self.event(name, fields)
        return self.folders[j]

    def switch_rows(self, j: int, events: Any) -> None:
        folder = self.folder_of(j, events)
        self.rows.close()
        self.rows = RowFile(folder, self.columns, self.stem)

    def switch_frames(self, j: int, events: Any) -> None:
        folder = self.folder_of(j, events)
        if self.canlog is not None:
            self.canlog.stop()
        self.canlog = self._open_frames(folder)

    def close(self) -> None:
        self.rows.close()
        self.events.close()
        if self.canlog is not None:
            self.canlog.stop()


def _writer_main(folder: str, stem: str, columns: tuple[str, ...], rows_spec: tuple, frames_spec: tuple | None,
                 frames_file: str | None, events: Any, stop: Any, status: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's to handle; we drain until told
    parent = os.getppid()
    try:
        files = _TrialFiles(folder, stem, columns, frames_file)
        rows = ShmRing(rows_spec[0], rows_spec[1], name=rows_spec[2])
        frames = ShmRing(frames_spec[0], frames_spec[1], name=frames_spec[2]) if frames_spec else None
    except UserError as exc:
        status.send(str(exc))
        return
    except Exception as exc:  # noqa: BLE001 - anything else is still one line to the user
        status.send(f"cannot open the logs in {folder}: {exc}")
        return
    status.send("ok")
    status.close()
    import can

    def drain_once() -> None:
        while True:
            try:
                name, fields = events.get_nowait()
            except queue.Empty:
                break
            files.event(name, fields)
        for r in rows.drain():
            if math.isnan(r[0]):
                files.switch_rows(int(r[1]), events)
            else:
                files.rows.row(r)
        if frames is not None:
            for t, fid, flags, dlc, data in frames.drain():
                if flags == MARKER_FLAG:
                    files.switch_frames(fid, events)
                elif files.canlog is not None:
                    files.canlog.on_message_received(can.Message(timestamp=t, arbitration_id=fid,
                                                                 is_extended_id=False, dlc=dlc, data=data[:dlc],
                                                                 is_rx=bool(flags & FLAG_RX)))
        files.rows.flush()

    try:
        while not stop.is_set():
            drain_once()
            if os.getppid() != parent:  # the loop's process died (SIGKILL): keep what it logged, and go
                break
            time.sleep(WRITER_PERIOD_S)
        time.sleep(WRITER_PERIOD_S)  # events put just before stop
        drain_once()
    finally:
        files.close()
        rows.close()
        if frames is not None:
            frames.close()
