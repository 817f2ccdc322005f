"""Nothing lost silently: torn rows, completion markers, free space, a full disk, and the
real-time log writer's health (stalled, dead, dropped rows, disk full).

The writer's health is judged by what it did (rows it took from the ring, rows on disk), never by a
sleep: a loaded machine may starve the writer for longer than any short sleep, and its heartbeat
(0.5 s) with it.

The full-disk tests mount a small tmpfs (root only).  Under CI=true they never skip: a tmpfs
that cannot be mounted fails them.
"""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import namedtuple
from pathlib import Path

import pytest

from bbw_sim.errors import LogError, UserError
from bbw_sim.io import diskspace
from bbw_sim.io.events import read_events
from bbw_sim.io.marker import check_complete, marker_name, read_marker
from bbw_sim.io.rtlog import RealtimeLog
from bbw_sim.io.triallog import TrialLogWriter, read_rows

REPO = Path(__file__).resolve().parents[2]
HEALTH_TIMEOUT_S = 30.0  # s, generous: how long a test waits for health() to change (never a measured duration)
COLS = ("t_s", "a_m", "b_n")
NO_CHECK = {diskspace.MARGIN_ENV: "0"}  # the free-space check off: these tests fill a disk on purpose


def wait_for(pred, what: str, timeout_s: float = HEALTH_TIMEOUT_S):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        v = pred()
        if v:
            return v
        time.sleep(0.01)
    raise AssertionError(f"{what} within {timeout_s} s")


def write_csv(path: Path, text: str) -> Path:
    path.write_bytes(text.encode())
    return path


# ------------------------------------------------------------------ readers
def test_a_torn_last_row_is_dropped_and_said(tmp_path):
    p = write_csv(tmp_path / "trial.csv", "t_s,a,b\n0,1,2\n0.001,1.5,2.5\n0.002,1.")
    notes: list[str] = []
    d = read_rows(p, notes=notes)
    assert list(d["t_s"]) == [0.0, 0.001]
    assert notes == ["trial.csv: last row is incomplete (cut by a crash or a full disk), dropped"]
    assert d.notes == notes  # said by the result too, for callers that pass no list
    assert read_rows(write_csv(tmp_path / "ok.csv", "t_s,a,b\n0,1,2\n")).notes == []


def test_a_torn_row_with_all_its_columns_is_still_dropped(tmp_path):
    """A value cut in the middle ("2.5" -> "2.") would parse as a wrong number: no newline, no row."""
    p = write_csv(tmp_path / "trial.csv", "t_s,a,b\n0,1,2\n0.001,1.5,2.")
    d = read_rows(p)
    assert list(d["b"]) == [2.0] and len(d.notes) == 1


def test_zero_bytes_after_a_crash_are_dropped_and_said(tmp_path):
    p = tmp_path / "trial.csv"
    p.write_bytes(b"t_s,a,b\n0,1,2\n0.001,1" + b"\0" * 300)
    d = read_rows(p)
    assert list(d["t_s"]) == [0.0]
    assert any("zero bytes" in n for n in d.notes) and any("incomplete" in n for n in d.notes), d.notes


@pytest.mark.parametrize(
    "body, line, what",
    [
        ("0,1,2\n0.001,x,2\n0.002,1,2\n", 3, "'x' is not a number"),
        ("0,1,2\n0.001,1_000,2\n", 3, "'1_000' is not a number"),
        ("0,1,2\n0.001, 1,2\n", 3, "' 1' is not a number"),
        ("0,1,2\n0.001,1\n0.002,1,2\n", 3, "has 2 values, the header 3"),
        ("0,1,2\n\n0.002,1,2\n", 3, "has 1 values"),
        ("0,1,2\n0.001,1,2,3\n", 3, "has 4 values"),
    ],
)
def test_a_bad_row_is_an_error_naming_file_and_line(tmp_path, body, line, what):
    p = write_csv(tmp_path / "trial.csv", "t_s,a,b\n" + body)
    with pytest.raises(LogError) as e:
        read_rows(p)
    assert str(p) in str(e.value) and f"line {line}" in str(e.value) and what in str(e.value), str(e.value)


def test_nan_and_inf_are_numbers(tmp_path):
    d = read_rows(write_csv(tmp_path / "trial.csv", "t_s,a,b\n0,nan,-inf\n0.001,inf,-1.5e-07\n"))
    assert math.isnan(d["a"][0]) and d["b"][0] == -math.inf and d["b"][1] == -1.5e-07


def test_a_torn_last_event_is_dropped_and_said(tmp_path):
    p = tmp_path / "trial.jsonl"
    p.write_text('{"event": "trial"}\n{"event": "end", "outco')
    ev = read_events(p)
    assert [e["event"] for e in ev] == ["trial"]
    assert ev.notes == ["trial.jsonl: last event is incomplete (cut by a crash or a full disk), dropped"]
    p.write_text('{"event": "trial"}\n{"event": \n{"event": "end"}\n')
    with pytest.raises(LogError, match="line 2"):
        read_events(p)


# ------------------------------------------------------------------ completion marker
def test_a_closed_trial_gets_a_marker_with_sizes_and_hashes(tmp_path):
    import hashlib

    out = tmp_path / "t"
    with TrialLogWriter(out, COLS) as log:
        log.event("trial", t_s=0.0)
        for k in range(250):
            log.row((k * 1e-3, 1.0, 2.0))
        log.event("end", t_s=0.249)
    m = read_marker(out)
    assert m is not None and m["rows"] == 250 and m["stem"] == "trial"
    names = {f["name"]: f for f in m["files"]}
    assert set(names) == {"trial.csv", "trial.jsonl"}
    for name, f in names.items():
        data = (out / name).read_bytes()
        assert f["bytes"] == len(data) and f["sha256"] == hashlib.sha256(data).hexdigest()
    assert check_complete(out) is None
    with open(out / "trial.csv", "a") as f:  # changed after the trial
        f.write("1,2,3\n")
    assert "completion marker says" in check_complete(out)


def test_a_trial_cut_by_an_error_gets_no_marker(tmp_path):
    out = tmp_path / "t"
    with pytest.raises(RuntimeError):
        with TrialLogWriter(out, COLS) as log:
            log.row((0.0, 1.0, 2.0))
            raise RuntimeError("the trial broke")
    assert not (out / marker_name()).exists()
    assert "no completion marker" in check_complete(out)
    assert len(read_rows(out / "trial.csv")["t_s"]) == 1  # what was written is kept


def test_a_write_error_names_the_file_and_keeps_what_was_written(tmp_path):
    import errno

    from bbw_sim.io.files import LogWriteError

    class FailingFile:
        """Stands in for the CSV once the device fails (EIO)."""

        def __init__(self, f):
            self.f = f

        def write(self, text):
            raise OSError(errno.EIO, "Input/output error")

        def __getattr__(self, name):
            return getattr(self.f, name)

    out = tmp_path / "t"
    log = TrialLogWriter(out, COLS)
    log.row((0.0, 1.0, 2.0))
    log.flush()
    log._rows._f = FailingFile(log._rows._f)
    with pytest.raises(LogWriteError) as e:
        log.row((0.001, 1.0, 2.0))
    assert str(e.value) == f"cannot write {out / 'trial.csv'}: Input/output error" and not e.value.disk_full
    assert log.try_event("end", t_s=0.001, outcome="aborted", abort_reason="log_write_failed")
    log.close_incomplete()
    assert list(read_rows(out / "trial.csv")["t_s"]) == [0.0]
    assert read_events(out / "trial.jsonl")[-1]["abort_reason"] == "log_write_failed"
    assert not (out / marker_name()).exists()


# ------------------------------------------------------------------ free space
def test_too_little_free_space_refuses_the_trial_in_one_line(tmp_path, monkeypatch, capsys):
    from bbw_sim.cli import main

    Usage = namedtuple("Usage", "total used free")
    monkeypatch.setattr(diskspace.shutil, "disk_usage", lambda p: Usage(10**9, 10**9 - 10**6, 10**6))
    monkeypatch.delenv(diskspace.MARGIN_ENV, raising=False)
    out = tmp_path / "t"
    assert main(["trial", "--model", "4", "--situation", "emergency-wet", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not enough free space" in err[0] and "1.0 MB free" in err[0], err
    assert not out.exists(), "nothing is written before the check"


def test_the_estimate_and_the_margin():
    need = diskspace.trial_bytes_estimate(23, 1000.0, 60.0, frames_per_s=3000.0)
    # every CSV cell at its widest "%.9g" form, every frame uncompressed: a bound, not a guess
    assert need >= 23 * 17 * 60_000 + 3000 * 60 * 48
    Usage = namedtuple("Usage", "total used free")
    real = shutil.disk_usage
    try:
        diskspace.shutil.disk_usage = lambda p: Usage(0, 0, int(need * diskspace.FREE_SPACE_MARGIN) - 1)
        with pytest.raises(UserError, match="not enough free space"):
            diskspace.check_free_space("/nonexistent/yet/out", need)  # the nearest existing parent is asked
        diskspace.shutil.disk_usage = lambda p: Usage(0, 0, int(need * diskspace.FREE_SPACE_MARGIN) + 1)
        diskspace.check_free_space("/nonexistent/yet/out", need)
    finally:
        diskspace.shutil.disk_usage = real


def test_a_full_disk_in_simulated_time_is_one_line_exit_2(small_disk):
    out = small_disk / "t"
    p = subprocess.run(
        [sys.executable, "-m", "bbw_sim", "trial", "--model", "4", "--situation", "emergency-wet", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
        env={**os.environ, **NO_CHECK},
    )
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert "disk full writing" in lines[0] and str(out / "trial.csv") in lines[0], lines[0]
    d = read_rows(out / "trial.csv")
    assert d["t_s"].size > 100, "the rows written before the disk filled are readable"
    assert all(abs(b - a - 1e-3) < 1e-9 for a, b in zip(d["t_s"][:-1], d["t_s"][1:])), "no row lost in between"
    ev = read_events(out / "trial.jsonl")
    assert ev[0]["event"] == "trial"
    if ev[-1]["event"] == "end":  # tried: it fits when the JSONL file still has room in its page
        assert ev[-1]["outcome"] == "aborted" and ev[-1]["abort_reason"] == "disk_full", ev[-1]
    assert not (out / marker_name()).exists() and check_complete(out) is not None


def test_without_the_free_space_check_override_a_small_disk_is_refused_up_front(small_disk):
    env = {k: v for k, v in os.environ.items() if k != diskspace.MARGIN_ENV}
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "bbw_sim",
            "trial",
            "--model",
            "4",
            "--situation",
            "emergency-wet",
            "--out",
            str(small_disk / "t"),
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=120,
        env=env,
    )
    assert p.returncode == 2 and "not enough free space" in p.stderr and len(p.stderr.strip().splitlines()) == 1, (
        p.stderr
    )


# ------------------------------------------------------------------ the real-time writer's health
def _rows(log: RealtimeLog, n: int, k0: int = 0) -> int:
    for k in range(k0, k0 + n):
        log.row((k * 1e-3, 1.0, 2.0))
    return k0 + n


def _drained(log: RealtimeLog) -> bool:
    """The writer has taken every row and frame queued so far out of its rings."""
    return log.rows.pending == 0 and (log.frames is None or log.frames.pending == 0)


def _healthy_once_drained(log: RealtimeLog) -> None:
    """Once the writer has drained its rings (it ran since the rows were queued), health() comes back
    None: a stall it reports on a loaded machine is over once it runs again, while a dead writer, a
    write error or a dropped row stays reported until the hang guard ends the wait."""
    wait_for(lambda: _drained(log), "the writer drained its rings")
    wait_for(lambda: log.health() is None, f"health() None again (last: {log.describe()})")


def test_a_healthy_writer_reports_none_and_marks_each_trial(tmp_path):
    import can

    log = RealtimeLog(tmp_path / "t0", COLS, frames_file="trial.blf")
    try:
        k = _rows(log, 300)
        log.frame(0.0, can.Message(arbitration_id=0x10, data=bytes(8)), received=False)
        log.event("end", t_s=0.3)
        assert log.next_trial(tmp_path / "t1")
        _rows(log, 200, k)
        _healthy_once_drained(log)
        # the writer settles trial 0 (files fsynced and closed, marker written) after passing its marker:
        # an ordering, waited for; only a writer that never settles it runs into the hang guard
        wait_for(lambda: log.settled(0), "the first trial whole on disk once the writer has passed its marker")
    finally:
        log.close()
    assert log.lost is None
    assert read_marker(tmp_path / "t0")["rows"] == 300 and read_marker(tmp_path / "t1")["rows"] == 200
    assert check_complete(tmp_path / "t0") is None and check_complete(tmp_path / "t1") is None


def test_a_stopped_writer_is_reported_stalled_then_recovers(tmp_path):
    log = RealtimeLog(tmp_path / "t", COLS)
    pid = log.proc.pid
    try:
        k = _rows(log, 100)
        wait_for(lambda: log.health() is None, "a healthy writer")
        os.kill(pid, signal.SIGSTOP)
        try:
            wait_for(lambda: log.health() == "log_writer_stalled", "health() reports the stopped writer")
            assert "stalled" in log.describe("log_writer_stalled")
            k = _rows(log, 500, k)  # rows logged while it is stopped wait in the ring
        finally:
            os.kill(pid, signal.SIGCONT)
        wait_for(lambda: log.health() is None, "the continued writer is healthy again")
    finally:
        log.close()
    assert log.lost is None and log.proc.exitcode == 0
    assert read_rows(tmp_path / "t" / "trial.csv")["t_s"].size == k
    assert check_complete(tmp_path / "t") is None  # nothing was dropped: the trial is complete


def test_closing_while_the_writer_is_stopped_still_saves_the_rows(tmp_path):
    log = RealtimeLog(tmp_path / "t", COLS)
    os.kill(log.proc.pid, signal.SIGSTOP)
    k = _rows(log, 400)
    wait_for(lambda: log.health() == "log_writer_stalled", "health() reports the stopped writer")
    log.close()  # continues the writer: it drains the ring and closes
    assert log.lost is None and log.proc.exitcode == 0
    assert read_rows(tmp_path / "t" / "trial.csv")["t_s"].size == k


def test_a_full_ring_is_reported_and_the_trial_gets_no_marker(tmp_path):
    log = RealtimeLog(tmp_path / "t", COLS, rate_hz=10.0)  # a ring of 30 s x 10 Hz = 300 rows
    cap = log.rows.capacity
    try:
        os.kill(log.proc.pid, signal.SIGSTOP)
        try:
            _rows(log, cap + 5)  # the last 5 cannot be queued
        finally:
            os.kill(log.proc.pid, signal.SIGCONT)
        assert log.dropped == 5
        wait_for(lambda: log.health() == "log_ring_dropped", "health() reports the dropped rows")
        assert "5 log rows or frames were dropped" in log.describe()
    finally:
        log.close()
    assert read_rows(tmp_path / "t" / "trial.csv")["t_s"].size == cap
    assert not (tmp_path / "t" / marker_name()).exists()


def test_a_next_trial_the_writer_cannot_open_is_reported_as_a_write_failure(tmp_path):
    taken = tmp_path / "t1"
    taken.mkdir()
    (taken / "trial.csv").write_text("someone else's\n")
    log = RealtimeLog(tmp_path / "t0", COLS)
    try:
        k = _rows(log, 50)
        log.next_trial(taken)
        _rows(log, 50, k)
        wait_for(lambda: log.health() == "log_write_failed", "health() reports the failed switch")
        assert "already exists" in log.error and str(taken) in log.error, log.error
    finally:
        log.close()
    assert log.proc.exitcode == 0 and log.lost == log.error
    assert (taken / "trial.csv").read_text() == "someone else's\n", "never overwritten"
    assert sorted(os.listdir(taken)) == ["trial.csv"], "nothing written into a folder that is taken"
    assert read_marker(tmp_path / "t0")["rows"] == 50, "the trial before the failure was complete: marked"


def test_a_killed_writer_is_reported_dead(tmp_path):
    log = RealtimeLog(tmp_path / "t", COLS)
    try:
        _rows(log, 50)
        os.kill(log.proc.pid, signal.SIGKILL)
        wait_for(lambda: log.health() == "log_writer_died", "health() reports the dead writer")
        assert "died" in log.describe()
    finally:
        log.close()
    assert log.lost is not None and "died" in log.lost


def test_a_full_disk_stops_the_writer_with_one_line_and_keeps_the_rows(small_disk, capfd):
    import can

    out = small_disk / "t"
    log = RealtimeLog(out, COLS, frames_file="trial.blf")
    log.event("trial", t_s=0.0)
    k = 0
    try:
        msg = can.Message(arbitration_id=0x10, data=bytes(range(8)))

        def push() -> str | None:
            nonlocal k
            for _ in range(500):
                log.row((k * 1e-3, 1.0 + k, 2.0 * k))
                log.frame(k * 1e-3, msg, received=bool(k & 1))
                k += 1
            time.sleep(0.005)
            return log.health()

        reason = wait_for(push, "health() reports the full disk", timeout_s=120)
        assert reason == "disk_full", log.describe(reason)
        err = log.error
        assert err.startswith("disk full writing ") and str(out) in err, err
        assert log.describe(reason) == err
        log.event("end", t_s=k * 1e-3, outcome="aborted", abort_reason=reason)
        time.sleep(0.2)
        assert log.health() == "disk_full" and log.proc.is_alive(), "the writer stays, keeps draining, is not dead"
    finally:
        log.close()
    assert log.proc.exitcode == 0 and log.lost == err
    assert "Traceback" not in capfd.readouterr().err
    d = read_rows(out / "trial.csv")
    assert d["t_s"].size > 0, "the rows written before the disk filled are readable"
    assert not (out / marker_name()).exists()
    ev = read_events(out / "trial.jsonl")
    assert ev[0]["event"] == "trial"
    if ev[-1]["event"] == "end":  # tried after the failure: there if the JSONL file had room in its page
        assert ev[-1]["abort_reason"] == "disk_full"


# ------------------------------------------------------------------ a trial the loop did not finish
ORPHAN_ROWS = 500  # rows the killed loop logged
ORPHAN = """
import os, signal, sys, time
from bbw_sim.io.rtlog import RealtimeLog
if __name__ == "__main__":
    log = RealtimeLog(sys.argv[1], ("t_s", "a_m", "b_n"), frames_file="trial.blf")
    log.event("trial", t_s=0.0)
    for k in range(int(sys.argv[2])):
        log.row((k * 1e-3, 1.0, 2.0))
    print(log.proc.pid, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)  # the loop dies; its writer still holds the rows
"""


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0] == "Z"
    except OSError:
        return True


def test_a_trial_whose_loop_was_killed_keeps_its_rows_without_a_marker(tmp_path):
    """SIGKILL of the loop's process: the writer sees its parent gone, writes every row it was given,
    closes the files synced, and writes no completion marker (the trial was cut)."""
    out = tmp_path / "t"
    p = subprocess.run(
        [sys.executable, "-c", ORPHAN, str(out), str(ORPHAN_ROWS)],
        capture_output=True,
        text=True,
        timeout=HEALTH_TIMEOUT_S,
        cwd=REPO,
    )
    assert p.returncode == -signal.SIGKILL, p.stderr
    writer = int(p.stdout.split()[0])
    wait_for(lambda: _gone(writer), "the orphaned writer ended")
    assert not (out / marker_name()).exists()
    assert check_complete(out) is not None
    assert read_rows(out / "trial.csv")["t_s"].size == ORPHAN_ROWS
    assert "end" not in [e["event"] for e in read_events(out / "trial.jsonl")]  # readable; no end: cut


def test_a_log_closed_as_incomplete_marks_only_the_trials_before(tmp_path):
    """close(complete=False) (a trial that never started, or an exception): the trials the loop switched
    away from keep their markers; the last one is closed synced, its rows kept, without a marker."""
    log = RealtimeLog(tmp_path / "t0", COLS, frames_file="trial.blf")
    try:
        k = _rows(log, 300)
        assert log.next_trial(tmp_path / "t1")
        _rows(log, 200, k)
    finally:
        log.close(complete=False)
    assert log.lost is None
    assert check_complete(tmp_path / "t0") is None and read_marker(tmp_path / "t0")["rows"] == 300
    assert not (tmp_path / "t1" / marker_name()).exists() and check_complete(tmp_path / "t1") is not None
    assert read_rows(tmp_path / "t1" / "trial.csv")["t_s"].size == 200


@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT, signal.SIGINT], ids=lambda s: s.name)
def test_the_writer_outlives_a_terminals_signals(tmp_path, sig):
    """A closed terminal (SIGHUP), Ctrl-\\ and Ctrl-C reach the whole process group: the writer ignores
    them (the loop handles them and closes the log), so the trial still closes whole, with its marker."""
    log = RealtimeLog(tmp_path / "t", COLS)
    try:
        k = _rows(log, 100)
        os.kill(log.proc.pid, sig)  # pending on the writer from here: it takes no row before it has handled it
        _rows(log, 100, k)
        # the rows queued after the signal were taken out of the ring: the writer ran after the signal
        wait_for(lambda: _drained(log) or not log.proc.is_alive(), "the writer drained its ring or died")
        assert log.proc.is_alive(), f"the writer died of {sig.name}: {log.describe()}"
        _healthy_once_drained(log)
    finally:
        log.close()
    assert log.lost is None and read_marker(tmp_path / "t")["rows"] == 200
