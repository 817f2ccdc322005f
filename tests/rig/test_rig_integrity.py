"""Nothing lost silently, in real time on the CI bus with the plant.

* A stopped (SIGSTOP) log writer aborts the trial: exit 2, one line naming the stalled writer,
  and on the bus (the independent listener, tests/support/buswatch.py) the simulator's MotorCommands go
  to enable=0 for good within STALL_REACTION_FRAMES of the stop, then SimFault shutdown; no row
  is lost (the writer is continued on the way out and saves what waited in the ring).
* A full disk under --out aborts the trial: exit 2, one line, the rows so far readable.

These run on the test bus of tools/ci-bus (as tests/timebase/test_rig_loop.py does).  Under CI=true they
never skip: a bus or a tmpfs that cannot be set up fails them.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from buswatch import Listener, on_bus
from conftest import REPO_ROOT

from bbw_sim.io.diskspace import MARGIN_ENV
from bbw_sim.io.events import read_events
from bbw_sim.io.marker import marker_name
from bbw_sim.io.rtlog import WRITER_PROCESS_NAME
from bbw_sim.io.triallog import read_rows

TRIAL_TIMEOUT_S = 90.0
START_TIMEOUT_S = 30.0  # s, for the trial to log its first rows
ROWS_BEFORE_STALL = 1500  # rows on disk (1.5 s of trial) before the writer is stopped
TICK_S = 0.001
EPOCH_SANITY_S = 86400.0  # s, the BLF's bus timestamps are on the epoch clock (time.time()): within a day of now
#: what the loop's log promises (README, "Logging"): the writer's heartbeat is looked at every 100 ms
#: (bbw_sim/timebase/live/loop.py HEALTH_CHECK_S), and a heartbeat older than 0.5 s is a stalled writer
#: (bbw_sim/io/rtlog.py WRITER_STALL_S); in loop ticks at 1 kHz:
HEALTH_CHECK_TICKS = int(round(0.1 / TICK_S))
WRITER_STALL_TICKS = int(round(0.5 / TICK_S))
#: the scheduler never runs more ticks than deadlines passed, but a tick up to a period late still runs:
#: a span of wall time holds at most its length in periods plus two ticks (one at each end)
SCHEDULER_SLACK_TICKS = 2
#: enable=1 MotorCommands after the test stopped the writer (its moment taken once kill() returned, so
#: its heartbeat is no newer): the loop runs at most WRITER_STALL_TICKS (+ the slack) until the
#: heartbeat is too old, then at most HEALTH_CHECK_TICKS until it looks, sending that tick's command first
STALL_REACTION_FRAMES = WRITER_STALL_TICKS + HEALTH_CHECK_TICKS + SCHEDULER_SLACK_TICKS


def bbw(*args: str) -> list[str]:
    return on_bus(sys.executable, "-m", "bbw_sim.cli", *args)


def start_trial(rig: Path, out: Path, env: dict | None = None) -> subprocess.Popen:
    args = [
        "trial",
        "--rig",
        str(rig),
        "--with-plant",
        "--model",
        "4",
        "--situation",
        "emergency-wet",
        "--out",
        str(out),
        "--display",
        "off",
        "--quiet",
    ]
    return subprocess.Popen(
        bbw(*args),
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env or {})},
        start_new_session=True,
    )  # its own group: see finish


def finish(proc: subprocess.Popen) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=TRIAL_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        # the whole group: killing the ci-bus wrapper alone leaves the trial and its log writer holding
        # the pipes, and this test would hang in communicate() until pytest's timeout says nothing useful
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f"the trial did not end within {TRIAL_TIMEOUT_S} s: {err}") from None


def our_lines(err: str) -> list[str]:
    return [ln for ln in err.strip().splitlines() if ln.strip() and not ln.startswith("ci-bus:")]


def _ppid(pid: int) -> int | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat[stat.rindex(")") + 2 :].split()[1])


def descendants_named(root: int, name: bytes) -> list[int]:
    """Processes below ``root`` whose /proc/PID/comm is ``name``."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            comm = (d / "comm").read_bytes().strip()
        except OSError:
            continue
        if comm != name:
            continue
        pid = p = int(d.name)
        while p not in (None, 0, 1):
            p = _ppid(p)
            if p == root:
                found.append(pid)
                break
    return found


def complete_rows(path: Path) -> list[list[str]]:
    """The complete rows on disk now (a row being written is left out)."""
    if not path.exists():
        return []
    text = path.read_text()
    lines = text.split("\n")
    return [ln.split(",") for ln in lines[1:-1]]


def wait_rows(path: Path, n: int, proc: subprocess.Popen) -> None:
    end = time.monotonic() + START_TIMEOUT_S + n * TICK_S
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"the trial ended before logging {n} rows: {proc.communicate()[1]}")
        if len(complete_rows(path)) >= n:
            return
        time.sleep(0.05)
    raise AssertionError(f"fewer than {n} rows in {path} within the time allowed")


def blf_last_stamp(blf: Path) -> float:
    """The timestamp of the last frame in a BLF (printed evidence of its clock, not of safety)."""
    import can

    with can.BLFReader(str(blf)) as reader:
        last = None
        for last in reader:  # noqa: B007 - the loop keeps the last frame
            pass
    assert last is not None, f"{blf} holds no frame"
    return last.timestamp


def test_a_stopped_log_writer_aborts_the_trial_with_the_motor_off(bus, tmp_path):
    which, rig = bus
    out = tmp_path / "t"
    trial = writer = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            trial = start_trial(rig, out)
            wait_rows(out / "trial.csv", ROWS_BEFORE_STALL, trial)
            writers = descendants_named(trial.pid, WRITER_PROCESS_NAME)
            assert len(writers) == 1, f"[{which}] log writer processes of the trial: {writers}"
            writer = writers[0]
            os.kill(writer, signal.SIGSTOP)
            t_stop = time.time()  # the writer is stopped from here on (on the clock of the listener's stamps)
            before = complete_rows(out / "trial.csv")  # what it wrote before: all there is until it continues
            _, err = finish(trial)
        finally:
            if writer is not None:
                try:
                    os.kill(writer, signal.SIGCONT)  # never leave a stopped process behind
                except ProcessLookupError:
                    pass
            if trial is not None and trial.poll() is None:
                os.killpg(trial.pid, signal.SIGKILL)
                trial.communicate()
        frames = listener.stop()
    lines = our_lines(err)
    assert trial.returncode == 2, f"[{which}] exit {trial.returncode}: {err}"
    assert len(lines) == 1 and "Traceback" not in err, f"[{which}] {err}"
    assert "stall" in lines[0] and "writer" in lines[0], f"[{which}] the line names the stalled writer: {lines[0]}"

    # the bus: the pedal was rendering (enable=1) after the writer stopped, so it is the stall that
    # switched it off, within STALL_REACTION_FRAMES commands, for good, then SimFault shutdown
    stop = frames.stop_after(frames.index_at(t_stop))
    assert stop.until_off >= 1, f"[{which}] the motor was off before the writer stopped: not the stall's doing: {stop}"
    assert stop.until_off <= STALL_REACTION_FRAMES, (
        f"[{which}] enable=1 for more than {STALL_REACTION_FRAMES} MotorCommands after the writer stopped: {stop}"
    )
    assert stop.commands > stop.until_off and stop.shutdown_follows, (
        f"[{which}] no disable frame then SimFault shutdown after the stall: {stop}"
    )

    # nothing was lost: the rows that waited in the ring while the writer was stopped are all there,
    # one for each trial tick after the stop (each sent one of those enable=1 MotorCommands)
    d = read_rows(out / "trial.csv")
    t = d["t_s"]
    assert np.allclose(np.diff(t), TICK_S), f"[{which}] the trial time has a gap: rows were lost"
    assert t.size - len(before) >= stop.until_off, (
        f"[{which}] {t.size - len(before)} rows saved after the stop for {stop.until_off} trial ticks on the bus"
    )
    # and the log says why
    ev = read_events(out / "trial.jsonl")
    end = ev[-1]
    assert end["event"] == "end" and end["outcome"] == "aborted", f"[{which}] {end}"
    assert end["abort_reason"] == "log_writer_stalled", f"[{which}] {end}"
    last = blf_last_stamp(out / "trial.blf")
    assert abs(last - t_stop) < EPOCH_SANITY_S, f"[{which}] the BLF's timestamps are not on the epoch clock"
    print(
        f"[{which}] writer stopped: {stop.until_off} enable=1 MotorCommands after it (bound {STALL_REACTION_FRAMES}), "
        f"{t.size - len(before)} rows saved after it"
    )
    # the marker certifies that the files are whole (the trial's outcome is in its end event): here every
    # row reached the disk once the writer was continued, so a marker, if written, must count them all
    marker = out / marker_name()
    if marker.exists():
        assert json.loads(marker.read_text())["rows"] == t.size, f"[{which}]"


def test_a_full_disk_aborts_the_trial_in_one_line_and_keeps_the_rows(bus, small_disk):
    which, rig = bus
    out = small_disk / "t"
    trial = start_trial(rig, out, env={MARGIN_ENV: "0"})  # the free-space check off: fill the disk on purpose
    try:
        _, err = finish(trial)
    finally:
        if trial.poll() is None:
            os.killpg(trial.pid, signal.SIGKILL)
            trial.communicate()
    lines = our_lines(err)
    assert trial.returncode == 2, f"[{which}] exit {trial.returncode}: {err}"
    assert len(lines) == 1 and "Traceback" not in err, f"[{which}] {err}"
    assert "disk full" in lines[0] and str(out) in lines[0], f"[{which}] {lines[0]}"
    d = read_rows(out / "trial.csv")
    assert d["t_s"].size > 100, f"[{which}] the rows written before the disk filled are readable"
    gaps = np.flatnonzero(~np.isclose(np.diff(d["t_s"]), TICK_S))
    assert gaps.size == 0, (
        f"[{which}] a gap in the rows that were kept: after rows {gaps[:5]} of {d['t_s'].size}, "
        f"t = {d['t_s'][gaps[:5]]} -> {d['t_s'][gaps[:5] + 1]}; {sorted(p.name for p in out.iterdir())}"
    )
    assert not (out / marker_name()).exists(), f"[{which}] a trial cut by a full disk has no completion marker"
    ev = read_events(out / "trial.jsonl")
    assert ev and ev[0]["event"] == "trial", f"[{which}]"
