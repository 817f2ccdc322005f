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
from .triallog import COLUMNS, TrialLogWriter

WRITER_PERIOD_S = 0.02  # s, the writer drains and flushes this often (on disk within 100 ms)
RING_SECONDS = 30.0  # s of 1 kHz rows the ring holds if the writer stalls
FRAME_RING_CAPACITY = 1 << 17  # frames (~40 s at 3 frames/ms)
FRAME_FORMAT = "dIBB8s"  # time s, arbitration id, flags (bit 0: received), dlc, data
WRITER_START_TIMEOUT_S = 20.0  # s, for the writer process to open its files
WRITER_STOP_TIMEOUT_S = 30.0  # s, for the writer to drain and close
FLAG_RX = 1


class RealtimeLog:
    def __init__(self, folder: str | Path, stem: str = "trial", columns: Sequence[str] = COLUMNS,
                 frames_file: str | None = None, rate_hz: float = 1000.0) -> None:
        self.folder = Path(folder)
        self.columns = tuple(columns)
        self.rows = ShmRing("d" * len(self.columns), int(RING_SECONDS * rate_hz))
        self.frames = ShmRing(FRAME_FORMAT, FRAME_RING_CAPACITY) if frames_file else None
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
        self.csv_path = self.folder / f"{stem}.csv"
        self.events_path = self.folder / f"{stem}.jsonl"
        self.frames_path = self.folder / frames_file if frames_file else None

    # ---------------------------------------------------------------- the loop's side (cheap)
    def row(self, values: tuple) -> None:
        self.rows.push(values)

    def frame(self, t_s: float, msg: Any, received: bool) -> None:
        if self.frames is not None:
            self.frames.push((t_s, msg.arbitration_id, FLAG_RX if received else 0, msg.dlc, bytes(msg.data)))

    def event(self, name: str, **fields: Any) -> None:
        self._events.put((name, fields))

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


def _writer_main(folder: str, stem: str, columns: tuple[str, ...], rows_spec: tuple, frames_spec: tuple | None,
                 frames_file: str | None, events: Any, stop: Any, status: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the loop's to handle; we drain until told
    parent = os.getppid()
    try:
        log = TrialLogWriter(folder, stem, columns)
        rows = ShmRing(rows_spec[0], rows_spec[1], name=rows_spec[2])
        frames = ShmRing(frames_spec[0], frames_spec[1], name=frames_spec[2]) if frames_spec else None
        canlog = None
        if frames_file:
            import can

            canlog = can.Logger(str(Path(folder) / frames_file))
    except UserError as exc:
        status.send(str(exc))
        return
    except Exception as exc:  # noqa: BLE001 - anything else is still one line to the user
        status.send(f"cannot open the logs in {folder}: {exc}")
        return
    status.send("ok")
    status.close()

    def drain_once() -> None:
        for r in rows.drain():
            log.row(r)
        if frames is not None and canlog is not None:
            import can

            for t, fid, flags, dlc, data in frames.drain():
                canlog.on_message_received(can.Message(timestamp=t, arbitration_id=fid, is_extended_id=False,
                                                       dlc=dlc, data=data[:dlc], is_rx=bool(flags & FLAG_RX)))
        while True:
            try:
                name, fields = events.get_nowait()
            except queue.Empty:
                break
            log.event(name, **{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                               for k, v in fields.items()})
        log.flush()

    try:
        while not stop.is_set():
            drain_once()
            if os.getppid() != parent:  # the loop's process died (SIGKILL): keep what it logged, and go
                break
            time.sleep(WRITER_PERIOD_S)
        time.sleep(WRITER_PERIOD_S)  # events put just before stop
        drain_once()
    finally:
        log.close()
        if canlog is not None:
            canlog.stop()
        rows.close()
        if frames is not None:
            frames.close()
