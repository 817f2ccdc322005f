"""What a study run shows and tells: the progress display's watch over the study's folders (a
thread of the study's process), and :class:`StudyReport`, what the run did."""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..io.session import STATUS_COMPLETE
from .files import SESSION_LABEL, SESSIONS, STAGING, STATUS_RUNNING, final_session, logged_rows, session_status

#: Progress: how often the folders are looked at for finished trials (s); a wait on the workers
#: (bbw_sim.study.executors) wakes this often too.
POLL_S = 0.5  # s


class ProgressWatch:
    """Counts the finished trials (their completion markers) of the subjects, finished or running, every
    POLL_S in its own thread, and shows subjects and trials done, trial-steps per second and time left."""

    def __init__(self, out: Path, bar: Any) -> None:
        self.out, self.bar = out, bar
        self.final: dict[str, tuple[int, int]] = {}  # label -> (trials, rows) of a finished subject
        self.running: dict[str, tuple[int, int]] = {}  # label -> (trials, rows) so far
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="study-progress", daemon=True)
        self.t0 = time.monotonic()
        self.rows0 = self._count()

    @staticmethod
    def _labels(folder: Path, prefix: str) -> list[str]:
        try:
            return [e.name[len(prefix) :] for e in os.scandir(folder) if e.name.startswith(prefix) and e.is_dir()]
        except OSError:
            return []

    def _count(self) -> int:
        for label in self._labels(self.out / SESSIONS, "sub-"):
            if label not in self.final and session_status(final_session(self.out, label)) == STATUS_COMPLETE:
                self.final[label] = logged_rows(final_session(self.out, label))
                self.running.pop(label, None)
        for label in self._labels(self.out / STAGING, ""):
            if label not in self.final:
                self.running[label] = logged_rows(self.out / STAGING / label / f"sub-{label}" / SESSION_LABEL)
        return sum(r for _t, r in self.final.values()) + sum(r for _t, r in self.running.values())

    def poll(self) -> None:
        rows = self._count()
        elapsed = time.monotonic() - self.t0
        rate = (rows - self.rows0) / elapsed if elapsed > 0 else 0.0
        trials = sum(t for t, _r in self.final.values()) + sum(t for t, _r in self.running.values())
        self.bar.update(len(self.final), trials, rate)

    def _loop(self) -> None:
        while not self._stop.wait(POLL_S):
            try:
                self.poll()
            except OSError:
                continue

    def __enter__(self) -> ProgressWatch:
        self.poll()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.poll()


@dataclass
class StudyReport:
    """What a study run did (``bbw-sim study`` prints it; the benchmark reads it).  Its fields keep the
    word driver (a subject of the study) where the benchmark and run_study read them."""

    out: Path
    drivers: int
    trials_per_driver: int
    ran: int = 0  # drivers run (to the end) by this call
    skipped: int = 0  # drivers finished before
    steps: int = 0  # trial-steps logged by this call
    cpu_s: float = 0.0  # s, CPU time of the sessions run by this call (all workers)
    drivers_wall_s: float = 0.0  # s, from the first chunk to the last driver
    analysis_wall_s: float = 0.0
    workers: int = 1
    where: str = "in-process"
    status: str = STATUS_RUNNING
    errors: list[str] = field(default_factory=list)
    effects: list[Any] = field(default_factory=list)
    analysis: Path | None = None
    log_bytes_estimate: int = 0
    finished: int = 0  # drivers finished in all, after this call
    #: Fig. 12's curves from the sessions this call ran (bbw_sim.analysis.phaseplane.KnownCurves)
    curves: dict[tuple[str, str], Any] = field(default_factory=dict)
    curves_bytes: int = 0
