"""Logging from the real-time loop without doing I/O in it.

:class:`RealtimeLog` gives the 1 kHz loop three cheap calls -- ``row``,
``frame`` and ``event`` -- and a writer process that drains them to disk:

* log rows (the trial CSV of :mod:`bbw_sim.io.rows_csv`, same columns, same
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
the trial it belongs to, without the loop ever waiting.  Once all of a trial's
files are closed the writer adds its completion marker
(:func:`~bbw_sim.io.marker.write_marker`); a trial cut by a write error, or
logged while any ring slot was dropped, gets none.  Nor does a trial whose
close was not orderly: the loop's process died (SIGKILL, a crash: the writer
sees its parent gone, drains what the rings hold, closes the files synced and
goes, leaving the last trial without a marker, so that
:func:`~bbw_sim.io.marker.check_complete` calls it incomplete with every row
kept), or the loop closed the log with ``close(complete=False)`` (a trial that
never started, or an exception).  A trial closed by :meth:`RealtimeLog.next_trial`
was closed in order by the loop and keeps its marker.

Nothing is lost silently.  :meth:`RealtimeLog.health` (cheap: the loop calls it
every 100 ms) returns None while all is well, else the reason to stop the trial:

* ``disk_full`` / ``log_write_failed``: the writer hit an error writing a file
  (ENOSPC, EIO, a folder that already exists...).  It records the error in
  shared memory (:attr:`RealtimeLog.error`, e.g. "disk full writing
  /x/trial.csv"), closes the trial's files without a marker, keeping what it
  wrote, writes nothing more except events of that trial (the ``end`` event, if
  there is room) and keeps draining the rings until closed;
* ``log_writer_died``: the writer process is gone;
* ``log_writer_stalled``: its heartbeat (a shared-memory time it renews every
  pass, and between the chunks of long work) is older than ``WRITER_STALL_S``:
  the writer is stopped (SIGSTOP) or starved, and the rows pile up in the ring;
* ``log_ring_dropped``: a row or frame could not be queued because a ring was full.

:meth:`RealtimeLog.describe` turns a reason into one line for the user.
"""

from __future__ import annotations

import ctypes
import math
import multiprocessing as mp
import os
import queue
import signal
import time
from collections.abc import Callable, Sequence
from multiprocessing import resource_tracker
from pathlib import Path
from typing import Any

from ..errors import UserError
from .events import EventFile
from .files import LogWriteError, fsync_folder
from .marker import marker_name, write_marker
from .ring import ShmRing
from .rows_csv import CsvRowFile

WRITER_PERIOD_S = 0.02  # s, the writer drains and flushes this often (on disk within 100 ms)
RING_SECONDS = 30.0  # s of 1 kHz rows the ring holds if the writer stalls
FRAME_RING_CAPACITY = 1 << 17  # frames (~40 s at 3 frames/ms)
FRAME_FORMAT = "dIBB8s"  # time s, arbitration id, flags (bit 0: received), dlc, data
WRITER_START_TIMEOUT_S = 20.0  # s, for the writer process to open its files
WRITER_STOP_TIMEOUT_S = 30.0  # s, for the writer to drain and close
WRITER_STALL_S = 0.5  # s, a writer heartbeat older than this is a stalled writer (health(): log_writer_stalled)
WRITER_CLOSE_STALL_S = 5.0  # s, close(): a writer whose heartbeat stops this long while draining is killed
WRITER_KILL_WAIT_S = 2.0  # s, for the writer to go after SIGTERM, then after SIGKILL
DRAIN_BATCH = 2000  # records per drain step (the heartbeat is renewed between steps)
FLAG_RX = 1
WRITER_SWITCH_TIMEOUT_S = 5.0  # s, for the next trial's folder to arrive after its marker
SWITCH_POLL_S = 0.05  # s, the writer renews its heartbeat this often while it waits for that folder
TRIAL_MESSAGE = "__next_trial__"  # event-queue message naming the next trial's folder
MARKER_FLAG = 0xFF  # frame-ring flags of a trial marker (a real frame has 0 or FLAG_RX)
ERROR_TEXT_BYTES = 1024  # room for the writer's error line in shared memory
WRITER_PROCESS_NAME = b"bbw-log-writer"  # the writer's name in ps and /proc/PID/comm (at most 15 bytes)
PR_SET_NAME = 15  # prctl option (linux/prctl.h)
# bytes of frames python-can's BLF writer gathers before it compresses and writes them (its default, 128 KiB,
# is about 1 s of frames at 3 frames/ms; 16 KiB is about 0.1 s: a crash loses about that much of trial.blf)
BLF_CONTAINER_BYTES = 16 * 1024

NO_TRIAL = -1  # the shared "trial without a marker" index while every trial may get its marker
#: signals a terminal sends to its whole foreground process group (Ctrl-C, Ctrl-\, hang-up): the loop
#: handles them (disable frame, end event, then close); the writer ignores them and drains until told
WRITER_IGNORED_SIGNALS = (signal.SIGINT, signal.SIGQUIT, signal.SIGHUP)
STATUS_OK, STATUS_DISK_FULL, STATUS_WRITE_FAILED = 0, 1, 2
REASONS = {STATUS_DISK_FULL: "disk_full", STATUS_WRITE_FAILED: "log_write_failed"}
HEALTH_REASONS = ("disk_full", "log_write_failed", "log_writer_died", "log_writer_stalled", "log_ring_dropped")


class RealtimeLog:
    def __init__(
        self,
        folder: str | Path,
        columns: Sequence[str],
        stem: str = "trial",
        frames_file: str | None = None,
        rate_hz: float = 1000.0,
        exact: Sequence[str] = (),
    ) -> None:
        # the helper processes start with the terminal's group signals blocked (inherited), so a closed
        # terminal's SIGHUP to the whole group cannot kill them under the loop: multiprocessing's
        # resource tracker (started here unless something started it before) and the writer
        start_resource_tracker()
        self.folder = Path(folder)
        self.columns = tuple(columns)
        self.exact = tuple(exact)  # columns written with round-trip precision (CsvRowFile)
        self.rows = ShmRing("d" * len(self.columns), max(1, int(RING_SECONDS * rate_hz)))
        self.frames = ShmRing(FRAME_FORMAT, FRAME_RING_CAPACITY) if frames_file else None
        self.trial_index = 0
        self.lost: str | None = None  # after close(): what could not be saved, if anything
        ctx = mp.get_context("spawn")
        self._heartbeat = ctx.RawValue(ctypes.c_double, time.monotonic())
        self._status = ctx.RawValue(ctypes.c_int, STATUS_OK)
        self._settled = ctx.RawValue(ctypes.c_int, -1)  # the last trial whose files are all closed and synced
        self._unmarked = ctx.RawValue(ctypes.c_int, NO_TRIAL)  # close(complete=False): this trial gets no marker
        self._error = ctx.RawArray(ctypes.c_char, ERROR_TEXT_BYTES)
        self._events: Any = ctx.Queue()
        self._stop = ctx.Event()
        parent, child = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(
            target=_writer_main,
            args=(
                str(self.folder),
                stem,
                (self.columns, self.exact),
                self.rows.spec(),
                self.frames.spec() if self.frames else None,
                frames_file,
                self._events,
                self._stop,
                child,
                (self._heartbeat, self._status, self._error, self._settled, self._unmarked),
            ),
            name="bbw-log-writer",
            daemon=False,
        )
        _shielded(self.proc.start)
        child.close()
        if not parent.poll(WRITER_START_TIMEOUT_S):
            self._kill()
            self._release()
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

    def settled(self, j: int) -> bool:
        """True once trial ``j`` (0 = the first) is whole on disk: files fsynced and closed, its
        completion marker written and fsynced.  The live driver arms trial j+1 only then."""
        return self._settled.value >= j

    def health(self) -> str | None:
        """None while the writer keeps up; else why the trial's log cannot be trusted (one of
        ``HEALTH_REASONS``, most specific first).  A few microseconds: call it every 100 ms."""
        code = self._status.value
        if code != STATUS_OK:
            return REASONS.get(code, "log_write_failed")
        if time.monotonic() - self._heartbeat.value > WRITER_STALL_S:
            return "log_writer_stalled" if self.proc.is_alive() else "log_writer_died"
        if not self.proc.is_alive():
            return "log_writer_died"
        if self.dropped:
            return "log_ring_dropped"
        return None

    @property
    def error(self) -> str | None:
        """The writer's error line (e.g. "disk full writing /x/trial.csv"), or None."""
        if self._status.value == STATUS_OK:
            return None
        return self._error.value.decode("utf-8", "replace") or "the log writer could not write its files"

    @property
    def error_text(self) -> str:
        """One line for what :meth:`health` reports now ("" while healthy): :meth:`describe` of it."""
        reason = self.health()
        return "" if reason is None else self.describe(reason)

    @property
    def heartbeat_age_s(self) -> float:
        """Seconds since the writer last showed it was running."""
        return time.monotonic() - self._heartbeat.value

    def describe(self, reason: str | None = None) -> str:
        """One line for ``reason`` (default: the current :meth:`health`), without a trailing stop."""
        reason = self.health() if reason is None else reason
        if reason in ("disk_full", "log_write_failed"):
            return self.error or reason.replace("_", " ")
        if reason == "log_writer_died":
            return f"the log writer process died (exit code {self.proc.exitcode})"
        if reason == "log_writer_stalled":
            return (
                f"the log writer stalled (no heartbeat for {self.heartbeat_age_s:.1f} s: stopped or starved; "
                f"rows wait in the ring)"
            )
        if reason == "log_ring_dropped":
            return f"{self.dropped} log rows or frames were dropped (the log ring was full: the writer fell behind)"
        return "the log is healthy" if reason is None else reason.replace("_", " ")

    # ---------------------------------------------------------------- end
    @property
    def dropped(self) -> int:
        return self.rows.dropped + (self.frames.dropped if self.frames else 0)

    def close(self, complete: bool = True) -> None:
        """Let the writer drain everything and close (the last trial gets its marker if complete;
        with ``complete`` false it gets none: its files are closed synced, every row kept, but
        the loop did not finish it -- it never started, or an exception cut it).
        A stopped writer (SIGSTOP) is continued first; one that stops making progress for
        ``WRITER_CLOSE_STALL_S`` is killed, and :attr:`lost` says what was not saved."""
        if not complete:
            self._unmarked.value = self.trial_index  # before the stop: the writer reads it when it closes
        self._stop.set()
        self._continue()  # a stopped writer still holds rows: let it save them
        deadline = time.monotonic() + WRITER_STOP_TIMEOUT_S
        killed = False
        continued = False
        while self.proc.is_alive():
            self.proc.join(WRITER_PERIOD_S)
            now = time.monotonic()
            age = now - self._heartbeat.value
            if not continued and age > WRITER_STALL_S:
                self._continue()  # stopped again since (or the first SIGCONT came too early)
                continued = True
            if self.proc.is_alive() and (now > deadline or age > WRITER_CLOSE_STALL_S):
                self._kill()
                killed = True
                break
        if killed:
            self.lost = (
                f"the log writer was killed after it stopped making progress; {self.rows.pending} rows were not written"
            )
        elif self.proc.exitcode not in (0, None):
            self.lost = f"the log writer process died (exit code {self.proc.exitcode})"
        elif self._status.value != STATUS_OK:
            self.lost = self.error
        if killed or self.proc.exitcode not in (0, None):
            self._events.cancel_join_thread()  # nobody reads the queue any more: do not wait for it at exit
        self._release()

    def _continue(self) -> None:
        if self.proc.is_alive():
            try:
                os.kill(self.proc.pid, signal.SIGCONT)  # harmless to a running process
            except OSError:
                pass

    def _kill(self) -> None:
        self.proc.terminate()
        self.proc.join(WRITER_KILL_WAIT_S)
        if self.proc.is_alive():
            self.proc.kill()  # SIGKILL also ends a stopped process
            self.proc.join(WRITER_KILL_WAIT_S)

    def _release(self) -> None:
        self.rows.close()
        if self.frames is not None:
            self.frames.close()


class _TrialFiles:
    """The writer's open files: rows, events and frames, each switched at its own marker.

    Trial j is complete once its three files are closed; then (and only if nothing has gone
    wrong) it gets its completion marker."""

    def __init__(
        self,
        folder: str,
        stem: str,
        columns: tuple[tuple[str, ...], tuple[str, ...]],
        frames_file: str | None,
        beat: Callable[[], None],
        dropped: Callable[[], int],
        report: Callable[[BaseException], None],
    ) -> None:
        (self.columns, self.exact), self.stem, self.frames_file = columns, stem, frames_file
        self.beat, self.dropped, self.report = beat, dropped, report
        self.folders = {0: folder}
        self.refused: set[int] = set()  # trials whose folder was taken: reported, their records dropped
        self.parts = ("rows", "events", "frames") if frames_file else ("rows", "events")
        self.open_parts: dict[int, set[str]] = {0: set(self.parts)}
        self.row_counts: dict[int, int] = {}
        self.rows_j = self.events_j = self.frames_j = 0
        self.failed = False
        self.marking = True  # False once the loop is known dead: the trials closed from then on get no marker
        self.unmarked: Callable[[], int] = lambda: NO_TRIAL  # the trial the loop closed with complete=False
        self.on_settled: Callable[[int], None] = lambda j: None  # trial j's files and marker are on disk
        self.rows: CsvRowFile | None = None
        self.events: EventFile | None = None
        self.canlog: Any = None
        self._refuse_taken(folder)
        self.rows = CsvRowFile(folder, self.columns, stem, self.exact)
        self.events = EventFile(folder, stem)
        self.canlog = self._open_frames(folder)

    def _frames_path(self, folder: str) -> Path:
        assert self.frames_file is not None
        return Path(folder) / self.frames_file

    def _open_frames(self, folder: str) -> Any:
        if not self.frames_file:
            return None
        import can

        path = self._frames_path(folder)
        if path.exists():
            raise UserError(f"{path} already exists; logs are never overwritten: choose another --out")
        kw = {"max_container_size": BLF_CONTAINER_BYTES} if path.suffix.lower() == ".blf" else {}
        try:
            return can.Logger(str(path), **kw)
        except OSError as exc:
            raise LogWriteError(path, exc) from None

    def _closed(self, j: int, part: str) -> None:
        """``part`` of trial j is closed (flushed, fsynced); the marker once all parts are."""
        if j in self.refused:
            return
        left = self.open_parts.setdefault(j, set(self.parts))
        left.discard(part)
        if left or self.failed:
            return
        del self.open_parts[j]
        if self.dropped():
            return  # rows or frames were lost while this trial was logged: not known complete
        if not self.marking or j == self.unmarked():
            return  # its loop died, or never finished it: closed and synced, but not known complete
        names = [f"{self.stem}.csv", f"{self.stem}.jsonl"] + ([self.frames_file] if self.frames_file else [])
        write_marker(self.folders[j], self.stem, names, self.row_counts.get(j, 0), self.beat)
        self.on_settled(j)

    # ------------------------------------------------------------ events
    def event(self, name: str, fields: dict) -> None:
        if name == TRIAL_MESSAGE:
            j = fields["index"]
            self.folders[j] = fields["folder"]
            self.open_parts.setdefault(j, set(self.parts))
            old, self.events = self.events, None
            old_j, self.events_j = self.events_j, j
            if old is not None:
                old.close()
                self._closed(old_j, "events")
            if not self.failed:
                try:
                    self._refuse_taken(fields["folder"])
                except UserError as exc:
                    # reported now (the loop stops the run); the trial before is still finished in full
                    self.refused.add(j)
                    self.open_parts.pop(j, None)
                    self.report(exc)
                    return
                self.events = EventFile(fields["folder"], self.stem)
            return
        if self.events is None:
            return
        clean = _json_safe(fields)
        if self.failed:
            try:  # after a failure: an event of the failed trial (its end) if there is room, nothing else
                self.events.event(name, **clean)
            except LogWriteError:
                pass
            return
        self.events.event(name, **clean)

    def _refuse_taken(self, folder: str) -> None:
        """A trial's files are all new: refuse the folder before writing any of them into it."""
        names = [f"{self.stem}.csv", f"{self.stem}.jsonl", marker_name(self.stem)] + (
            [self.frames_file] if self.frames_file else []
        )
        for name in names:
            p = Path(folder) / name
            if p.exists():
                raise UserError(f"{p} already exists; logs are never overwritten: choose another --out")

    def folder_of(self, j: int, events: Any) -> str:
        end = time.monotonic() + WRITER_SWITCH_TIMEOUT_S
        while j not in self.folders:
            self.beat()
            left = end - time.monotonic()
            if left <= 0:
                raise RuntimeError(f"trial {j}'s folder never arrived")
            try:
                name, fields = events.get(timeout=min(SWITCH_POLL_S, left))
            except queue.Empty:
                continue
            self.event(name, fields)
        return self.folders[j]

    # ------------------------------------------------------------ rows and frames
    def row(self, r: tuple) -> None:
        if self.rows is not None:  # None: a refused trial's rows
            self.rows.row(r)

    def flush(self) -> None:
        if self.rows is not None:
            self.rows.flush()
        f = getattr(self.canlog, "file", None)
        if f is not None:
            try:
                f.flush()  # the containers written so far (python-can leaves them in its file buffer)
            except OSError as exc:
                raise LogWriteError(self._frames_path(self.folders[self.frames_j]), exc) from None

    def switch_rows(self, j: int, events: Any) -> None:
        folder = self.folder_of(j, events)
        self._close_rows()
        self.beat()
        self.rows_j = j
        if j not in self.refused:
            self.rows = CsvRowFile(folder, self.columns, self.stem, self.exact)

    def _close_rows(self) -> None:
        old, self.rows = self.rows, None
        if old is None:
            return
        self.row_counts[self.rows_j] = old.rows
        old.close()
        self._closed(self.rows_j, "rows")

    def frame(self, msg: Any) -> None:
        if self.canlog is None:
            return
        try:
            self.canlog.on_message_received(msg)
        except OSError as exc:
            raise LogWriteError(self._frames_path(self.folders[self.frames_j]), exc) from None

    def switch_frames(self, j: int, events: Any) -> None:
        folder = self.folder_of(j, events)
        self._close_frames()
        self.beat()
        self.frames_j = j
        if j not in self.refused:
            self.canlog = self._open_frames(folder)

    def _close_frames(self) -> None:
        old, self.canlog = self.canlog, None
        if old is None:
            return
        path = self._frames_path(self.folders[self.frames_j])
        try:
            old.stop()
            fd = os.open(path, os.O_RDONLY)  # python-can closes without fsync: fsync it here
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            _abandon_canlog(old)
            raise LogWriteError(path, exc) from None
        fsync_folder(path.parent)
        self._closed(self.frames_j, "frames")

    # ------------------------------------------------------------ end
    def close(self) -> None:
        """Close everything (synced); the last trial gets its marker.  Raises on a write error."""
        self._close_rows()
        if self.events is not None:
            ev, self.events = self.events, None
            ev.close()
            self._closed(self.events_j, "events")
        self._close_frames()

    def fail(self, disk_full: bool = False) -> None:
        """After a write error: no marker from now on; rows and frames closed (on a full disk
        without another write, which would only leave a torn tail; else synced, keeping what
        their buffers hold); the events file stays open for the failed trial's last events."""
        self.failed = True
        rows, self.rows = self.rows, None
        if rows is not None:
            if disk_full:
                rows.abandon()
            else:
                try:
                    rows.close()
                except LogWriteError:
                    pass
        canlog, self.canlog = self.canlog, None
        if canlog is not None:
            if disk_full:
                _abandon_canlog(canlog)
            else:
                try:
                    canlog.stop()
                except OSError:
                    _abandon_canlog(canlog)

    def abandon(self) -> None:
        self.fail(disk_full=True)
        if self.events is not None:
            try:
                self.events.close()
            except LogWriteError:
                pass
            self.events = None


def start_resource_tracker() -> None:
    """Start multiprocessing's resource tracker now (a no-op if it runs), immune to the signals a
    terminal sends its whole process group (``WRITER_IGNORED_SIGNALS``: a closed terminal's SIGHUP
    would kill it, and the processes still using shared memory would print warnings and tracebacks
    on the way out).  Call it before the first process or shared memory of a live run (the display,
    the monitor, this module's rings): the tracker is started by whichever comes first."""
    _shielded(resource_tracker.ensure_running)


def _shielded(start: Callable[[], Any]) -> Any:
    """``start()`` with ``WRITER_IGNORED_SIGNALS`` blocked in this thread: a process it starts inherits
    the block (a signal sent to it is held, never acted on, until it unblocks it), while one sent to
    us meanwhile stays pending and is handled as soon as the block is lifted (nothing is lost)."""
    try:
        old = signal.pthread_sigmask(signal.SIG_BLOCK, WRITER_IGNORED_SIGNALS)
    except (AttributeError, OSError, ValueError):
        return start()
    try:
        return start()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _json_safe(v: Any) -> Any:
    """``v`` with every non-finite float, however deeply nested (a run of no ticks has NaN timing
    figures), as None: JSON has no NaN."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_json_safe(x) for x in v]
    return v


def _abandon_canlog(log: Any) -> None:
    f = getattr(log, "file", None)
    if f is None:
        return
    try:
        os.close(f.fileno())
    except (OSError, ValueError):
        pass
    try:
        f.close()
    except (OSError, ValueError):
        pass


def _error_line(exc: BaseException) -> tuple[int, str]:
    """(status code, one line) for an error the writer met."""
    if isinstance(exc, LogWriteError):
        return (STATUS_DISK_FULL if exc.disk_full else STATUS_WRITE_FAILED), str(exc)
    if isinstance(exc, UserError):
        return STATUS_WRITE_FAILED, str(exc)
    if isinstance(exc, OSError):
        where = f" {exc.filename}" if exc.filename else ""
        return STATUS_WRITE_FAILED, f"cannot write the logs{where}: {exc.strerror or exc}"
    return STATUS_WRITE_FAILED, f"the log writer failed: {type(exc).__name__}: {exc}"


def _name_process(name: bytes) -> None:
    """Give this process a name ``ps`` and /proc/PID/comm show (Linux; best effort)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_NAME, ctypes.c_char_p(name[:15]), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _writer_main(
    folder: str,
    stem: str,
    columns: tuple[tuple[str, ...], tuple[str, ...]],
    rows_spec: tuple,
    frames_spec: tuple | None,
    frames_file: str | None,
    events: Any,
    stop: Any,
    status: Any,
    shared: tuple,
) -> None:
    for sig in WRITER_IGNORED_SIGNALS:  # the loop's to handle; we drain until told (or the loop is gone)
        signal.signal(sig, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, WRITER_IGNORED_SIGNALS)  # blocked by _shielded while we started
    _name_process(WRITER_PROCESS_NAME)
    heartbeat, state, error, settled, unmarked = shared
    parent = os.getppid()

    def beat() -> None:
        heartbeat.value = time.monotonic()

    def report(exc: BaseException) -> None:
        """Record an error for health() and RealtimeLog.error (the first one stays)."""
        if state.value != STATUS_OK:
            return
        code, text = _error_line(exc)
        error.value = text.encode("utf-8")[: ERROR_TEXT_BYTES - 1]
        state.value = code  # after the text: a reader that sees the code finds the text

    rows: ShmRing | None = None
    frames: ShmRing | None = None
    try:
        rows = ShmRing(rows_spec[0], rows_spec[1], name=rows_spec[2])
        frames = ShmRing(frames_spec[0], frames_spec[1], name=frames_spec[2]) if frames_spec else None
        ring_rows, ring_frames = rows, frames
        files = _TrialFiles(
            folder,
            stem,
            columns,
            frames_file,
            beat,
            lambda: ring_rows.dropped + (ring_frames.dropped if ring_frames else 0),
            report,
        )
        files.on_settled = lambda j: setattr(settled, "value", max(settled.value, j))
        files.unmarked = lambda: unmarked.value
    except Exception as exc:  # noqa: BLE001 - anything is one line to the user
        status.send(str(exc) if isinstance(exc, UserError) else f"cannot open the logs in {folder}: {exc}")
        for ring in (rows, frames):
            if ring is not None:
                ring.close()
        return
    beat()
    status.send("ok")
    status.close()
    import can

    def fail(exc: BaseException) -> None:
        report(exc)
        files.fail(disk_full=_error_line(exc)[0] == STATUS_DISK_FULL)

    def drain_once() -> None:
        while True:
            try:
                name, fields = events.get_nowait()
            except queue.Empty:
                break
            files.event(name, fields)
        while True:
            batch = rows.drain(DRAIN_BATCH)
            for r in batch:
                if files.failed:
                    break
                if math.isnan(r[0]):
                    files.switch_rows(int(r[1]), events)
                else:
                    files.row(r)
            if frames is not None:
                for t, fid, flags, dlc, data in frames.drain(DRAIN_BATCH):
                    if files.failed:
                        break
                    if flags == MARKER_FLAG:
                        files.switch_frames(fid, events)
                    else:
                        files.frame(
                            can.Message(
                                timestamp=t,
                                arbitration_id=fid,
                                is_extended_id=False,
                                dlc=dlc,
                                data=data[:dlc],
                                is_rx=bool(flags & FLAG_RX),
                            )
                        )
            beat()
            if len(batch) < DRAIN_BATCH and (frames is None or frames.pending == 0):
                break
        if not files.failed:
            files.flush()

    def pass_once() -> None:
        try:
            drain_once()
        except Exception as exc:  # noqa: BLE001 - every error is recorded, none kills the writer
            fail(exc)
        if files.failed:  # keep the rings and the queue moving: the loop must never see them block
            try:
                drain_once()
            except Exception:  # noqa: BLE001
                pass

    orphaned = False
    try:
        while not stop.is_set():
            beat()
            pass_once()
            if os.getppid() != parent and not stop.is_set():
                # the loop's process died (SIGKILL, a crash) without closing the log: keep what it
                # logged, and go; the trial it was in was not finished, so it gets no marker
                orphaned = True
                break
            time.sleep(WRITER_PERIOD_S)
        beat()
        time.sleep(WRITER_PERIOD_S)  # events put just before stop
        pass_once()  # trials the loop switched away from in order still get their markers here
        if orphaned:
            files.marking = False
    finally:
        if files.failed:
            files.abandon()
        else:
            try:
                files.close()
            except Exception as exc:  # noqa: BLE001
                fail(exc)
                files.abandon()
        rows.close()
        if frames is not None:
            frames.close()
