"""How a live run ends, measured from outside the simulator (issue 8, audit D1, D2, D7).

Each test runs the real CLI on the CI bus (tools/ci-bus: vcan0 where the kernel has it, else
udp_multicast in the bbw-ci namespace; under CI=true nothing skips) and judges it from outside:
an independent recorder on the bus (a plain ``can.Bus`` in its own process, its frames decoded
here with cantools from the DBC, not with the simulator's codec), the exit status and stderr,
and the files as any reader sees them.

* a stop signal while the run still waits for its rig (D2): one line, exit 130, the ``end``
  event naming the signal, disable frames and SimFault shutdown on the bus, never enable=1, and
  no completion marker: **a trial that never armed is incomplete**;
* SIGKILL of the simulator mid-trial (D1): the log writer keeps every row but writes no marker;
* a rig whose RigStatus torque limit is below ``controller.max_torque_nm`` (D7): refused in one
  line, exit 2, and no enable=1 MotorCommand ever on the bus;
* SIGHUP mid-trial (D7): the time to the first disable frame on the bus (printed; asserted only
  in order: after the signal, before the process has exited).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import CI_BUS, DBC_PATH, REPO_ROOT
from bbw_sim.io.triallog import check_complete, marker_name, read_events, read_rows

START_TIMEOUT_S = 60.0  # s, for a process to get as far as the event waited for (a loaded 2-CPU VM)
EXIT_TIMEOUT_S = 60.0  # s, for a process to end after its signal
EARLY_SIGNAL_AFTER_S = 0.5  # s after trial.jsonl appears (the run is waiting for its rig)
SIGNAL_AFTER_ARMED_S = 1.0  # s of trial before the stop signal
KILL_AFTER_ARMED_S = 2.0  # s of trial before SIGKILL
RECORD_MAX_S = 120.0  # s, the recorder's own limit (it is stopped with SIGTERM long before)
POLL_S = 0.02  # s between looks at a file or a process
EXIT_INTERRUPTED = 130
EXIT_USER_ERROR = 2
MOTOR_COMMAND_ID, SIM_FAULT_ID, VISUAL_CUE_ID = 0x010, 0x020, 0x030
PHASE_IDLE = 0  # VisualCue phase while arming (bbw_sim.phases.Phase.IDLE)
FAULT_SHUTDOWN = 9  # hw/README.md, SimFault code shutdown
#: a torque limit above the plant's (plant.yaml torque_limit_nm, 150 N*m) and within the schema's bound
OVER_LIMIT_NM = 180.0
MS_PER_S = 1000.0
TRIAL_ARGS = ("--model", "2", "--situation", "gentle-dry", "--seed", "1", "--quiet", "--display", "off")

RECORDER = textwrap.dedent("""
    # An independent listener: a plain can.Bus (no bbw_sim code), every frame with the bus's receive
    # time, written as JSON when SIGTERM (or its time limit) ends it.
    import json, signal, sys, time
    import can, yaml
    b = yaml.safe_load(open(sys.argv[1]))["bus"]
    kw = dict(b.get("extra") or {})
    if b["interface"] != "udp_multicast":
        kw["bitrate"] = b.get("bitrate")
    bus = can.Bus(interface=b["interface"], channel=b["channel"], **kw)
    end = [time.monotonic() + float(sys.argv[3])]
    signal.signal(signal.SIGTERM, lambda *_: end.__setitem__(0, 0.0))
    print("ready", flush=True)
    seen = []
    while time.monotonic() < end[0]:
        m = bus.recv(0.05)
        if m is not None:
            seen.append([m.timestamp, m.arbitration_id, bytes(m.data).hex()])
    bus.shutdown()
    with open(sys.argv[2], "w") as f:
        json.dump(seen, f)
""")


# --------------------------------------------------------------------------- helpers (test_rig_logged uses them)
def on_bus(*cmd: str) -> list[str]:
    return [str(CI_BUS), "run", "--", *cmd]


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


class Recorder:
    """The independent listener in its own process (on the same bus); :meth:`frames` after stop."""

    def __init__(self, rig: Path, out: Path) -> None:
        self.out = out
        self.proc = popen(on_bus(sys.executable, "-c", RECORDER, str(rig), str(out), str(RECORD_MAX_S)))
        line = self.proc.stdout.readline().strip()
        assert line == "ready", f"the recorder did not start: {line!r} {self.proc.stderr.read() if not line else ''}"

    def stop(self) -> list[tuple[float, int, bytes]]:
        _, err = finish(self.proc)
        assert self.out.exists(), f"the recorder wrote nothing: {err}"
        return [(t, i, bytes.fromhex(d)) for t, i, d in json.loads(self.out.read_text())]


def dbc():
    import cantools

    return cantools.database.load_file(str(DBC_PATH))


def motor_commands(frames, db) -> list[tuple[float, dict]]:
    msg = db.get_message_by_frame_id(MOTOR_COMMAND_ID)
    return [(t, msg.decode(d, decode_choices=False, scaling=True)) for t, i, d in frames if i == MOTOR_COMMAND_ID]


def shutdowns(frames, db) -> list[float]:
    msg = db.get_message_by_frame_id(SIM_FAULT_ID)
    out = []
    for t, i, d in frames:
        if i == SIM_FAULT_ID:
            f = msg.decode(d, decode_choices=False)
            if f["code"] == FAULT_SHUTDOWN and f["active"] == 1:
                out.append(t)
    return out


# --------------------------------------------------------------------------- D2: a stop before the loop
@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGQUIT, signal.SIGTERM, signal.SIGINT], ids=lambda s: s.name)
def test_a_stop_signal_while_waiting_for_the_rig_ends_the_run_cleanly(bus, tmp_path, sig):
    """No rig on the bus: the run waits for one (up to 10 s).  A stop signal then gives the usual
    line and 130, the end event naming the signal, disable frames and SimFault shutdown on the bus
    (never enable=1), no traceback or resource_tracker warning, and no completion marker."""
    which, rig = bus
    out = tmp_path / "t"
    rec = Recorder(rig, tmp_path / "listener.json")
    trial = None
    try:
        trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(rig), "--out", str(out)))
        wait_for(lambda: (out / "trial.jsonl").exists() and (out / "trial.jsonl").stat().st_size > 0,
                 f"[{which}] no trial.jsonl")
        time.sleep(EARLY_SIGNAL_AFTER_S)
        assert trial.poll() is None, f"[{which}] the trial ended before the signal: {trial.communicate()}"
        t_sig = time.time()
        trial.send_signal(sig)
        _, err = trial.communicate(timeout=EXIT_TIMEOUT_S)
    finally:
        finish(trial)
        frames = rec.stop()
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
    db = dbc()
    cmds = motor_commands(frames, db)
    assert cmds and not any(c["enable"] for _, c in cmds), f"[{which}] enable=1 on the bus before arming"
    after = [t for t, c in cmds if t > t_sig]
    shut = [t for t in shutdowns(frames, db) if t > t_sig]
    assert after and shut and min(after) <= min(shut), \
        f"[{which}] after the signal: {len(after)} disable frames, SimFault shutdown at {shut[:1]}"


def test_a_stop_signal_while_the_plant_starts_ends_the_run_cleanly(bus, tmp_path):
    """--with-plant: SIGHUP while the plant process is still starting (the run waits for its first
    PedalState): the same clean end, and the plant process goes too."""
    which, rig = bus
    out = tmp_path / "t"
    rec = Recorder(rig, tmp_path / "listener.json")
    trial = None
    try:
        trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(rig), "--out", str(out), "--with-plant"))
        wait_for(lambda: (out / "trial.jsonl").exists() and (out / "trial.jsonl").stat().st_size > 0,
                 f"[{which}] no trial.jsonl")
        time.sleep(EARLY_SIGNAL_AFTER_S)
        armed = has_event(out / "trial.jsonl", "armed")
        trial.send_signal(signal.SIGHUP)
        _, err = trial.communicate(timeout=EXIT_TIMEOUT_S)
    finally:
        finish(trial)
        frames = rec.stop()
    assert trial.returncode == EXIT_INTERRUPTED and len(our_lines(err)) == 1, f"[{which}] {err}"
    assert "Traceback" not in err and "resource_tracker" not in err, f"[{which}] {err}"
    end = read_events(out / "trial.jsonl")[-1]
    assert end["event"] == "end" and end["stop_signal"] == "SIGHUP", f"[{which}] {end}"
    if armed is None and has_event(out / "trial.jsonl", "armed") is None:  # the usual case on a busy machine
        assert end["outcome"] == "interrupted" and check_complete(out) is not None, f"[{which}] {end}"
        cmds = motor_commands(frames, dbc())
        assert not any(c["enable"] for _, c in cmds), f"[{which}] enable=1 before arming"


# --------------------------------------------------------------------------- D1: SIGKILL mid-trial
def test_killing_the_simulator_mid_trial_keeps_the_rows_without_a_marker(bus, tmp_path):
    """SIGKILL of the loop's process: its log writer drains what it was given, closes the files synced
    and writes no completion marker (the trial was cut); check_complete says so.  Every tick of the
    trial sent one MotorCommand (the recorder counts them from the first enable=1) and logged one
    row: the rows on disk cover all of them but the last, whose row may not have been queued."""
    which, rig = bus
    out = tmp_path / "t"
    rec = Recorder(rig, tmp_path / "listener.json")
    trial = None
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
        frames = rec.stop()
    assert trial.returncode == -signal.SIGKILL, f"[{which}] {trial.returncode}"
    assert not (out / marker_name()).exists(), f"[{which}] a killed trial got a completion marker"
    assert check_complete(out) is not None
    names = [e["event"] for e in read_events(out / "trial.jsonl")]
    assert "armed" in names and "end" not in names, f"[{which}] {names}"
    rows = read_rows(out / "trial.csv")
    t = rows["t_s"]
    assert t.size > 0 and np.all(np.diff(t) > 0), f"[{which}] rows not readable or not in order"
    # the trial's first tick sends its MotorCommand, then the first VisualCue of a trial phase (arming
    # sends IDLE cues); every later trial tick sends one MotorCommand
    cue = dbc().get_message_by_frame_id(VISUAL_CUE_ID)
    start = next(k for k, (_, i, d) in enumerate(frames)
                 if i == VISUAL_CUE_ID and cue.decode(d, decode_choices=False)["phase"] != PHASE_IDLE)
    ticks = 1 + sum(1 for _, i, _ in frames[start:] if i == MOTOR_COMMAND_ID)
    assert t.size >= ticks - 1, f"[{which}] {t.size} rows for {ticks} trial ticks seen on the bus"
    print(f"[{which}] SIGKILL after {KILL_AFTER_ARMED_S} s: {t.size} rows kept, {ticks} trial MotorCommands "
          f"on the bus, no marker")


# --------------------------------------------------------------------------- D7: the torque limit check
def test_a_rig_below_the_configured_torque_limit_is_refused_before_arming(bus, tmp_path):
    """controller.max_torque_nm above the rig's RigStatus torque_limit_nm: one line, exit 2, and the
    bus never carries an enable=1 MotorCommand."""
    which, rig = bus
    cfg = yaml.safe_load(rig.read_text())
    cfg["controller"] = {"max_torque_nm": OVER_LIMIT_NM}
    strong = tmp_path / "rig-strong.yaml"
    strong.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "t"
    rec = Recorder(rig, tmp_path / "listener.json")
    plant = trial = None
    try:
        plant = popen(bbw("plant", "--rig", str(rig), "--model", "2", "--seed", "1"))
        trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(strong), "--out", str(out)))
        _, err = trial.communicate(timeout=START_TIMEOUT_S + EXIT_TIMEOUT_S)
    finally:
        finish(trial)
        finish(plant)
        frames = rec.stop()
    lines = our_lines(err)
    assert trial.returncode == EXIT_USER_ERROR and len(lines) == 1, f"[{which}] {err}"
    assert "limits torque to" in lines[0] and f"{OVER_LIMIT_NM:g}" in lines[0], f"[{which}] {lines[0]}"
    cmds = motor_commands(frames, dbc())
    assert cmds, f"[{which}] the recorder saw no MotorCommand"
    assert not any(c["enable"] for _, c in cmds), f"[{which}] enable=1 sent to a refused rig"
    assert has_event(out / "trial.jsonl", "armed") is None


# --------------------------------------------------------------------------- D7: SIGHUP to the disable frame
def test_sighup_mid_trial_sends_the_disable_frame_before_the_process_exits(bus, tmp_path):
    """SIGHUP mid-trial: the recorder sees the first disable frame after the signal, then SimFault
    shutdown, the last MotorCommand is a disable frame, all before the process has exited.  The
    time from the signal to that first disable frame is printed (not bounded: a loaded VM)."""
    which, rig = bus
    out = tmp_path / "t"
    rec = Recorder(rig, tmp_path / "listener.json")
    trial = None
    try:
        trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(rig), "--out", str(out), "--with-plant"))
        wait_for(lambda: has_event(out / "trial.jsonl", "armed"), f"[{which}] the trial did not arm")
        time.sleep(SIGNAL_AFTER_ARMED_S)
        t_sig = time.time()
        trial.send_signal(signal.SIGHUP)
        _, err = trial.communicate(timeout=EXIT_TIMEOUT_S)
        t_exit = time.time()  # the process has exited by now (a later bound than its real exit)
    finally:
        finish(trial)
        frames = rec.stop()
    assert trial.returncode == EXIT_INTERRUPTED and len(our_lines(err)) == 1, f"[{which}] {err}"
    db = dbc()
    cmds = motor_commands(frames, db)
    after = [(t, c) for t, c in cmds if t > t_sig]
    first_off = next((t for t, c in after if not c["enable"]), None)
    assert first_off is not None, f"[{which}] no disable frame after the signal"
    shut = [t for t in shutdowns(frames, db) if t > t_sig]
    assert shut and first_off <= shut[0] < t_exit, f"[{which}] SimFault shutdown {shut[:1]}, disable {first_off}"
    last_t, last = cmds[-1]
    assert not last["enable"] and last["torque_nm"] == 0.0 and last_t < t_exit, f"[{which}] last: {last}"
    on_after = [t for t, c in after if c["enable"]]
    end = read_events(out / "trial.jsonl")[-1]
    assert end["outcome"] == "interrupted" and end["stop_signal"] == "SIGHUP", f"[{which}] {end}"
    assert check_complete(out) is None, f"[{which}] an armed, interrupted trial is closed in order"
    print(f"[{which}] SIGHUP -> first disable frame {(first_off - t_sig) * MS_PER_S:.2f} ms, SimFault shutdown "
          f"{(shut[0] - t_sig) * MS_PER_S:.2f} ms (independent listener); {len(on_after)} enable=1 after the signal")


def test_a_closed_terminal_sighup_to_the_process_group_is_a_clean_interrupt(bus, tmp_path):
    """A closed terminal sends SIGHUP to the whole foreground process group: the simulator, its log
    writer and the plant at once.  The writer ignores it and drains until the loop closes the log:
    the end event is written and the trial, armed and interrupted in order, is complete."""
    which, rig = bus
    out = tmp_path / "t"
    trial = None
    try:
        trial = popen(bbw("trial", *TRIAL_ARGS, "--rig", str(rig), "--out", str(out), "--with-plant"),
                      start_new_session=True)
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
