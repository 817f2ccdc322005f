"""Closing one trial's logs while the next trial runs: one job at a time, in order, in a thread.

A simulated session spends about a third of its time closing each trial's logs: the Parquet
write, the fsyncs (the disk's time, not the CPU's) and the completion marker.  The compiled trial
loop runs without the GIL, so a thread can do that while the next trial is computed.  The order
of a session's records stays what it was: trial k's logs are closed, its marker written and its
summary.csv row appended (one job) before trial k+1's job starts, and at most one job is ever
pending -- a crash loses at most the trial being closed and the one being computed, neither of
which is in summary.csv, so a resume runs both again.
"""

from __future__ import annotations

import threading
from typing import Callable


class InOrder:
    """Runs jobs in one background thread each, one after the other: :meth:`submit` first waits for
    the job before (and raises what it raised); :meth:`wait` waits for the last one.  A job's
    exception is raised, once, by the next :meth:`submit` or :meth:`wait`."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def submit(self, job: Callable[[], None]) -> None:
        self.wait()

        def run() -> None:
            try:
                job()
            except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread by wait()
                self._error = exc

        self._thread = threading.Thread(target=run, name=self.name)
        self._thread.start()

    def wait(self) -> None:
        """Wait for the job running, if any; raise its exception, if it raised one."""
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._error is not None:
            exc, self._error = self._error, None
            raise exc

    @property
    def busy(self) -> bool:
        return self._thread is not None and self._thread.is_alive()
