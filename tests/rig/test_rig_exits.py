"""How a live run ends, measured from outside the simulator.

Each test runs the real CLI on the CI bus (tools/ci-bus: vcan0 where the kernel has it, else
udp_multicast in the bbw-ci namespace; under CI=true nothing skips) and judges it from outside:
the independent listener on the bus (tests/support/buswatch.py: a plain ``can.Bus`` in its own process,
its frames decoded with cantools from the DBC, not with the simulator's codec), the exit status
and stderr, and the files as any reader sees them.  Bounds are frame counts, never durations.

* a stop signal while the run still waits for its rig: one line, exit 130, the ``end`` event
  naming the signal, disable frames and SimFault shutdown on the bus, never enable=1, and no
  completion marker: **a trial that never armed is incomplete**;
* SIGKILL of the simulator mid-trial: the log writer keeps every row but writes no marker;
* a rig whose RigStatus torque limit is below ``controller.max_torque_nm``: refused in one line,
  exit 2, and no enable=1 MotorCommand ever on the bus;
* SIGHUP mid-trial: at most SIGNAL_REACTION_FRAMES enable=1 commands after the signal, then the
  disable frame, never enable=1 after it, SimFault shutdown, all before the process has exited.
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
import pytest
import yaml
from buswatch import (
    MOTOR_COMMAND_ID,
    SIGNAL_REACTION_FRAMES,
    VISUAL_CUE_ID,
    Listener,
    assert_stopped_by_signal,
    is_shutdown,
    on_bus,
    send_signal,
)
from conftest import REPO_ROOT

from bbw_sim.io.events import read_events
from bbw_sim.io.marker import check_complete, marker_name
from bbw_sim.io.triallog import read_rows

START_TIMEOUT_S = 60.0  # s, for a process to get as far as the event waited for (a loaded 2-CPU VM)
EXIT_TIMEOUT_S = 60.0  # s, for a process to end after its signal
EARLY_SIGNAL_AFTER_S = 0.5  # s after trial.jsonl appears (the run is waiting for its rig)
SIGNAL_AFTER_ARMED_S = 1.0  # s of trial before the stop signal
KILL_AFTER_ARMED_S = 2.0  # s of trial before SIGKILL
POLL_S = 0.02  # s between looks at a file or a process
EXIT_INTERRUPTED = 130
EXIT_USER_ERROR = 2
PHASE_IDLE = 0  # VisualCue phase while arming (bbw_sim.phases.Phase.IDLE)
#: a torque limit above the plant's (plant.yaml torque_limit_nm, 150 N*m) and within the schema's bound
OVER_LIMIT_NM = 180.0
MS_PER_S = 1000.0
TRIAL_ARGS = ("--model", "2", "--situation", "gentle-dry", "--seed", "1", "--quiet", "--display", "off")


# --------------------------------------------------------------------------- helpers (test_rig_logged uses them)
def bbw(*args: str) -> list[str]:
    return on_bus(sys.executable, "-m", "bbw_sim.cli", *args)


def popen(cmd: list[str], **kw) -> subprocess.Popen:
    return subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def finish(proc: subprocess.Popen | None, sig: int = signal.SIGTERM) -> tuple[str, str]:
    """End ``proc`` (if it still runs) and collect its output."""
    if proc is None:
        return "", ""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.communicate(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()


def our_lines(stderr: str) -> list[str]:
    """stderr without tools/ci-bus's own line."""
    return [ln for ln in stderr.strip().splitlines() if ln and not ln.startswith("ci-bus:")]


def wait_for(pred, what: str, timeout_s: float = START_TIMEOUT_S):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        got = pred()
        if got:
            return got
        time.sleep(POLL_S)
    raise AssertionError(f"{what} within {timeout_s:.0f} s")


def has_event(path: Path, name: str):
    if not path.exists():
        return None
    for line in path.read_text().splitlines():
        try:
            e = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line being written
        if e.get("event") == name:
            return e
    return None


def writer_children(pid: int) -> list[int]:
    """The log-writer processes (by their name in /proc/PID/comm) that ``pid`` started."""
    found = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids = (task / "children").read_text().split()
        except OSError:
            continue
        for k in kids:
            try:
                if Path(f"/proc/{k}/comm").read_text().strip() == "bbw-log-writer":
                    found.append(int(k))
            except OSError:
                pass
    return found


def gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0] == "Z"  # a zombie has exited
    except OSError:
        return True


# --------------------------------------------------------------------------- a stop before the loop
@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT, signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_stop_signal_while_waiting_for_the_rig_ends_the_run_cleanly(bus, tmp_path, sig):
    """No rig on the bus: the run waits for one (up to 10 s).  A stop signal then gives the usual
    line and 130, the end event naming the signal, disable frames and SimFault shutdown on the bus
    (never enable=1), no traceback or resource_tracker warning, and no completion marker."""
    which, rig = bus
    out = tmp_path / "t"
    trial = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(rig), "--out", str(out)))
            wait_for(
                lambda: (out / "trial.jsonl").exists() and (out / "trial.jsonl").stat().st_size > 0,
                f"[{which}] no trial.jsonl",
            )
            time.sleep(EARLY_SIGNAL_AFTER_S)
            assert trial.poll() is None, f"[{which}] the trial ended before the signal: {trial.communicate()}"
            t_sig = send_signal(trial, sig)
            _, err = trial.communicate(timeout=EXIT_TIMEOUT_S)
        finally:
            finish(trial)
        frames = listener.stop()
    lines = our_lines(err)
    assert trial.returncode == EXIT_INTERRUPTED, f"[{which}] exit {trial.returncode}: {err}"
    assert len(lines) == 1 and "interrupted" in lines[0] and "disable frame sent" in lines[0], f"[{which}] {err}"
    assert "Traceback" not in err and "resource_tracker" not in err, f"[{which}] {err}"
    ev = read_events(out / "trial.jsonl")
    assert [e["event"] for e in ev] == ["trial", "end"], f"[{which}] {[e['event'] for e in ev]}"
    assert ev[-1]["outcome"] == "interrupted" and ev[-1]["stop_signal"] == sig.name, f"[{which}] {ev[-1]}"
    # a trial that never armed is incomplete (no rows, no marker), and says so to any reader
    assert not (out / marker_name()).exists(), f"[{which}] a trial that never started has a completion marker"
    assert check_complete(out) is not None
    assert read_rows(out / "trial.csv")["t_s"].size == 0
    cmds = frames.commands_after(-1)  # a command the listener missed counts as enable=1
    assert cmds and not any(cmds), (
        f"[{which}] enable=1 (or a missed command) on the bus before arming: {cmds.count(True)}"
    )
    stop = assert_stopped_by_signal(frames, t_sig, f"[{which}] {sig.name} before arming")
    assert stop.until_off == 0, f"[{which}] {stop}"


def test_a_stop_signal_while_the_plant_starts_ends_the_run_cleanly(bus, tmp_path):
    """--with-plant: SIGHUP while the plant process is still starting (the run waits for its first
    PedalState): the same clean end, and the plant process goes too."""
    which, rig = bus
    out = tmp_path / "t"
    trial = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(rig), "--out", str(out), "--with-plant"))
            wait_for(
                lambda: (out / "trial.jsonl").exists() and (out / "trial.jsonl").stat().st_size > 0,
                f"[{which}] no trial.jsonl",
            )
            time.sleep(EARLY_SIGNAL_AFTER_S)
            armed = has_event(out / "trial.jsonl", "armed")
            t_sig = send_signal(trial, signal.SIGHUP)
            _, err = trial.communicate(timeout=EXIT_TIMEOUT_S)
        finally:
            finish(trial)
        frames = listener.stop()
    assert trial.returncode == EXIT_INTERRUPTED and len(our_lines(err)) == 1, f"[{which}] {err}"
    assert "Traceback" not in err and "resource_tracker" not in err, f"[{which}] {err}"
    end = read_events(out / "trial.jsonl")[-1]
    assert end["event"] == "end" and end["stop_signal"] == "SIGHUP", f"[{which}] {end}"
    assert_stopped_by_signal(frames, t_sig, f"[{which}] SIGHUP while the plant starts")
    if armed is None and has_event(out / "trial.jsonl", "armed") is None:  # the usual case on a busy machine
        assert end["outcome"] == "interrupted" and check_complete(out) is not None, f"[{which}] {end}"
        assert not any(frames.commands_after(-1)), f"[{which}] enable=1 (or a missed command) before arming"


# --------------------------------------------------------------------------- SIGKILL mid-trial
def test_killing_the_simulator_mid_trial_keeps_the_rows_without_a_marker(bus, tmp_path):
    """SIGKILL of the loop's process: its log writer drains what it was given, closes the files synced
    and writes no completion marker (the trial was cut); check_complete says so.  Every tick of the
    trial sent one MotorCommand (the listener counts them from the first enable=1) and logged one
    row: the rows on disk cover all of them but the last, whose row may not have been queued."""
    which, rig = bus
    out = tmp_path / "t"
    trial = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(rig), "--out", str(out), "--with-plant"))
            wait_for(lambda: has_event(out / "trial.jsonl", "armed"), f"[{which}] the trial did not arm")
            writers = writer_children(trial.pid)
            assert len(writers) == 1, f"[{which}] the simulator's log writer: {writers}"
            time.sleep(KILL_AFTER_ARMED_S)
            trial.kill()
            trial.communicate(timeout=EXIT_TIMEOUT_S)
            wait_for(lambda: gone(writers[0]), f"[{which}] the log writer did not end after its loop was killed")
        finally:
            finish(trial)
        frames = listener.stop()
    assert trial.returncode == -signal.SIGKILL, f"[{which}] {trial.returncode}"
    assert not (out / marker_name()).exists(), f"[{which}] a killed trial got a completion marker"
    assert check_complete(out) is not None
    names = [e["event"] for e in read_events(out / "trial.jsonl")]
    assert "armed" in names and "end" not in names, f"[{which}] {names}"
    rows = read_rows(out / "trial.csv")
    t = rows["t_s"]
    assert t.size > 0 and np.all(np.diff(t) > 0), f"[{which}] rows not readable or not in order"
    # the trial's first tick sends its MotorCommand, then the first VisualCue of a trial phase (arming
    # sends IDLE cues); every later trial tick sends one MotorCommand (the listener's missed ones counted)
    start = frames.first(lambda f: f.frame_id == VISUAL_CUE_ID and f["phase"] not in (None, PHASE_IDLE))
    assert start is not None, f"[{which}] no VisualCue of a trial phase on the bus"
    ticks = 1 + len(frames.commands_after(start.index))
    assert t.size >= ticks - 1, f"[{which}] {t.size} rows for {ticks} trial ticks seen on the bus"
    print(
        f"[{which}] SIGKILL after {KILL_AFTER_ARMED_S} s: {t.size} rows kept, {ticks} trial MotorCommands "
        f"on the bus, no marker"
    )


# --------------------------------------------------------------------------- the torque limit check
def test_a_rig_below_the_configured_torque_limit_is_refused_before_arming(bus, tmp_path):
    """controller.max_torque_nm above the rig's RigStatus torque_limit_nm: one line, exit 2, and the
    bus never carries an enable=1 MotorCommand."""
    which, rig = bus
    cfg = yaml.safe_load(rig.read_text())
    cfg["controller"] = {"max_torque_nm": OVER_LIMIT_NM}
    strong = tmp_path / "rig-strong.yaml"
    strong.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "t"
    plant = trial = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            plant = popen(bbw("plant", "--rig", str(rig), "--model", "2", "--seed", "1"))
            trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(strong), "--out", str(out)))
            _, err = trial.communicate(timeout=START_TIMEOUT_S + EXIT_TIMEOUT_S)
        finally:
            finish(trial)
            finish(plant)
        frames = listener.stop()
    cmds = frames.commands_after(-1)
    assert cmds, f"[{which}] the listener saw no MotorCommand"
    assert not any(cmds), f"[{which}] enable=1 (or a missed command) sent to a refused rig: {cmds.count(True)}"
    lines = our_lines(err)
    assert trial.returncode == EXIT_USER_ERROR and len(lines) == 1, f"[{which}] {err}"
    assert "limits torque to" in lines[0] and f"{OVER_LIMIT_NM:g}" in lines[0], f"[{which}] {lines[0]}"
    assert has_event(out / "trial.jsonl", "armed") is None


# --------------------------------------------------------------------------- SIGHUP to the disable frame
def test_sighup_mid_trial_sends_the_disable_frame_before_the_process_exits(bus, tmp_path):
    """SIGHUP mid-trial, on the bus: at most SIGNAL_REACTION_FRAMES enable=1 MotorCommands after the
    signal, then the disable frame, never enable=1 after it, then SimFault shutdown; the last
    MotorCommand is a disable frame; all before the process has exited.  The time from the signal
    to that first disable frame is printed (not bounded: a loaded VM)."""
    which, rig = bus
    out = tmp_path / "t"
    trial = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(rig), "--out", str(out), "--with-plant"))
            wait_for(lambda: has_event(out / "trial.jsonl", "armed"), f"[{which}] the trial did not arm")
            time.sleep(SIGNAL_AFTER_ARMED_S)
            t_sig = send_signal(trial, signal.SIGHUP)  # (just before, just after the kill())
            _, err = trial.communicate(timeout=EXIT_TIMEOUT_S)
            t_exit = time.time()  # the process has exited by now (a later bound than its real exit)
        finally:
            finish(trial)
        frames = listener.stop()
    assert trial.returncode == EXIT_INTERRUPTED and len(our_lines(err)) == 1, f"[{which}] {err}"
    stop = assert_stopped_by_signal(frames, t_sig, f"[{which}] SIGHUP")
    assert stop.last_command.t < t_exit and stop.shutdown.t < t_exit, f"[{which}] frames after the exit: {stop}"
    end = read_events(out / "trial.jsonl")[-1]
    assert end["outcome"] == "interrupted" and end["stop_signal"] == "SIGHUP", f"[{which}] {end}"
    assert check_complete(out) is None, f"[{which}] an armed, interrupted trial is closed in order"
    first_off = frames.first(
        lambda f: f.frame_id == MOTOR_COMMAND_ID and f["enable"] == 0, frames.index_at(t_sig[0]) + 1
    )
    shutdown = frames.first(is_shutdown, first_off.index)
    print(
        f"[{which}] SIGHUP -> first disable frame {(first_off.t - t_sig[0]) * MS_PER_S:.2f} ms, SimFault shutdown "
        f"{(shutdown.t - t_sig[0]) * MS_PER_S:.2f} ms (independent listener); {stop.before_first_off} enable=1 "
        f"after the signal (bound {SIGNAL_REACTION_FRAMES})"
    )


def test_a_closed_terminal_sighup_to_the_process_group_is_a_clean_interrupt(bus, tmp_path):
    """A closed terminal sends SIGHUP to the whole foreground process group: the simulator, its log
    writer and the plant at once.  The writer ignores it and drains until the loop closes the log:
    the end event is written and the trial, armed and interrupted in order, is complete."""
    which, rig = bus
    out = tmp_path / "t"
    trial = None
    try:
        trial = popen(
            bbw("trial", *TRIAL_ARGS, "--rig", str(rig), "--out", str(out), "--with-plant"), start_new_session=True
        )
        wait_for(lambda: has_event(out / "trial.jsonl", "armed"), f"[{which}] the trial did not arm")
        time.sleep(SIGNAL_AFTER_ARMED_S)
        os.killpg(trial.pid, signal.SIGHUP)
        _, err = trial.communicate(timeout=EXIT_TIMEOUT_S)
    finally:
        if trial is not None and trial.poll() is None:
            os.killpg(trial.pid, signal.SIGKILL)
        finish(trial)
    assert trial.returncode == EXIT_INTERRUPTED and len(our_lines(err)) == 1, f"[{which}] {err}"
    end = read_events(out / "trial.jsonl")[-1]
    assert end["event"] == "end" and end["stop_signal"] == "SIGHUP", f"[{which}] {end}"
    assert check_complete(out) is None, f"[{which}] {check_complete(out)}"
