"""Closing one trial's logs while the next trial runs: one job at a time, in order, in a thread.

A simulated session spends about a third of its time closing each trial's logs: the Parquet
write, the fsyncs (the disk's time, not the CPU's) and the completion marker.  The compiled trial
loop runs without the GIL, so a thread can do that while the next trial is computed.  The order
of a session's records stays what it was: trial k's logs are closed, its marker written and its
summary.csv row appended (one job) before trial k+1's job starts, and at most one job is ever
pending -- a crash loses at most the trial being closed and the one being computed, neither of
which is in summary.csv, so a resume runs both again.

One thread runs every job of a session: it keeps its write buffer
(:func:`bbw_sim.io.files.write_buffer`), and fresh memory is dear on a virtual machine.
"""

from __future__ import annotations

import threading
from collections.abc import Callable


class InOrder:
    """Runs jobs in one background thread, one after the other: :meth:`submit` first waits for the
    job before (and raises what it raised); :meth:`wait` waits for the last one; :meth:`close` ends
    the thread.  A job's exception is raised, once, by the next :meth:`submit` or :meth:`wait`."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._cv = threading.Condition()
        self._job: Callable[[], None] | None = None
        self._running = False
        self._closed = False
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None

    def _loop(self) -> None:
        while True:
            with self._cv:
                while self._job is None and not self._closed:
                    self._cv.wait()
                if self._job is None:
                    return
                job = self._job
            try:
                job()
            except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread by wait()
                with self._cv:
                    self._error = exc
            with self._cv:
                self._job, self._running = None, False
                self._cv.notify_all()

    def submit(self, job: Callable[[], None]) -> None:
        self.wait()
        with self._cv:
            if self._closed:
                raise RuntimeError(f"{self.name}: closed")
            if self._thread is None:
                self._thread = threading.Thread(target=self._loop, name=self.name, daemon=True)
                self._thread.start()
            self._job, self._running = job, True
            self._cv.notify_all()

    def wait(self) -> None:
        """Wait for the job running, if any; raise its exception, if it raised one."""
        with self._cv:
            while self._running:
                self._cv.wait()
            exc, self._error = self._error, None
        if exc is not None:
            raise exc

    def close(self) -> None:
        """Wait for the job running (its exception is dropped: call :meth:`wait` first to get it), then
        end the thread."""
        with self._cv:
            while self._running:
                self._cv.wait()
            self._closed = True
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    @property
    def busy(self) -> bool:
        with self._cv:
            return self._running
