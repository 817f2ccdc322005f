"""Each attack of issue 8 on the CI bus, between processes: a third process (tests/attacker.py)
against a simulator (`bbw-sim trial --rig`) and the virtual plant (`bbw-sim plant`).

Measured from outside the code under test: what the rig applied is the plant's own log of the
torque it fed to the mechanics (plant.csv) and the MotorFeedback frames an independent listener
process recorded (its own BLF, kernel receive times); when the simulator stopped commanding torque
is read from the BLF's bus timestamps (kernel receive times of the attacker's frames, send times of
the simulator's), never from the simulator's own decision.  The torque the rig applied is bounded
by the genuine commands: the forged command is never applied, not even for one tick (rig rule
R1b).  Under CI=true nothing here skips.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
import yaml

from attacker import SPOOF_STROKE_M
from conftest import DBC_PATH, REPO_ROOT
from bbw_sim.io.triallog import read_events, read_rows
from bbw_sim.rig.protocol import NODE_RIG, RigProtocol
from bbw_sim.trial import load_config
from test_rig_loop import (RECORDER, TRIAL_TIMEOUT_S, _start_plant, _start_trial, _stop, bbw, on_bus,  # noqa: F401
                           wait_for_event)

CFG = load_config(rig="ci")
PERIOD_S = CFG.dt
ATTACK_AFTER_S = 2.0  # s of trial before the attack (the lead car has not braked yet)
ATTACK_S = 1.5  # s the attacker keeps at it
PULL_LIMIT_NM = CFG.plant.pull_limit_nm
PROTO = RigProtocol.from_dbc(DBC_PATH, node=NODE_RIG)
MC_ID, PS_ID = PROTO.frame_id("MotorCommand"), PROTO.frame_id("PedalState")
MF_ID = PROTO.frame_id("MotorFeedback")
TORQUE_RESOLUTION_NM = 0.01  # N*m, the DBC's scaling of the torque signals
RECORDER_S = 120.0  # s the independent listener records at most (stopped by SIGTERM when the run is over)
#: the frame ID each reacting attacker answers (at most one forged frame per genuine one)
REACTS_TO = {"hijack": MC_ID, "pedal": PS_ID}
ATTACKER_BACKLOG_FRAMES = 100  # genuine frames a reacting attacker may have queued before its first answer
IN_FLIGHT_TICKS = 1  # the simulator's tick that had decided before the forged frame arrived
#: N*m, the most the rig's torque may move in one tick (plant.yaml max_slew_nm_per_s x the tick)
SLEW_STEP_NM = CFG.plant.max_slew_nm_per_s * PERIOD_S
STROKE_MATCH_M = 1e-6  # m, a recorded stroke equal to the attacker's


def _attack(rig: Path, mode: str, torque: float) -> subprocess.Popen:
    return subprocess.Popen(on_bus(sys.executable, str(REPO_ROOT / "tests" / "attacker.py"), mode, str(rig),
                                   str(ATTACK_S), str(torque)),
                            cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _decoded(layout, m):
    """The decoded frame of a recorded message, None when it does not unpack (not a valid payload)."""
    u = layout.unpack(m.data)
    return u[0] if u is not None else None


def _frames(blf: Path):
    with can.LogReader(str(blf)) as reader:
        return list(reader)


def _our_commands_after(frames, t0: float):
    """(time, decoded) of the MotorCommands the simulator sent after bus time t0."""
    layout = PROTO.layout("MotorCommand")
    return [(m.timestamp, _decoded(layout, m)) for m in frames
            if m.arbitration_id == MC_ID and not m.is_rx and m.timestamp > t0]


def _one_line(err: str) -> str:
    ours = [ln for ln in err.strip().splitlines() if not ln.startswith("ci-bus:")]
    assert len(ours) == 1 and "Traceback" not in err, err
    return ours[0]


def _run_attack(bus, tmp_path, mode: str, torque: float):
    which, rig = bus
    plant_log = tmp_path / "plant"
    stats = tmp_path / "plant-stats.json"
    listener = tmp_path / "listener.blf"
    rec = subprocess.Popen(on_bus(sys.executable, "-c", RECORDER, str(rig), str(listener), str(RECORDER_S)),
                           cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True)
    plant = trial = att = None
    try:
        assert rec.stdout.readline().strip() == "ready", f"[{which}] the listener did not start"
        plant = subprocess.Popen(bbw("plant", "--rig", str(rig), "--model", "2", "--seed", "1", "--log-dir",
                                     str(plant_log), "--stats", str(stats)),
                                 cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        out = tmp_path / "t"
        trial = _start_trial(rig, out)
        wait_for_event(out / "trial.jsonl", "armed", 30)
        time.sleep(ATTACK_AFTER_S)
        att = _attack(rig, mode, torque)
        _, err = trial.communicate(timeout=TRIAL_TIMEOUT_S)
        aout, aerr = att.communicate(timeout=60)
    finally:
        for proc in (trial, att, plant):
            if proc is not None:
                _stop(proc)
        rec.send_signal(signal.SIGTERM)  # the listener finishes its BLF
        _stop(rec)
    report = json.loads(aout.strip().splitlines()[-1]) if aout.strip() else {"error": aerr}
    assert "error" not in report, f"[{which}] attacker: {report}"
    return Run(which, trial.returncode, err, out, plant_log, json.loads(stats.read_text()), report, listener)


class Run:
    def __init__(self, which, rc, err, out, plant_log, stats, report, listener) -> None:
        self.which, self.rc, self.err, self.out, self.plant_log = which, rc, err, out, plant_log
        self.stats, self.report, self.listener = stats, report, listener

    def __iter__(self):  # which, rc, err, out, plant_log, stats, report
        return iter((self.which, self.rc, self.err, self.out, self.plant_log, self.stats, self.report))


def _genuine_torque_bounds(frames) -> tuple[float, float]:
    """N*m, the least and most torque of the enable=1 MotorCommands the simulator sent (0 included)."""
    cmds = [f.torque_nm for _, f in _our_commands_after(frames, 0.0) if f is not None and f.enable]
    return min([0.0, *cmds]), max([0.0, *cmds])


def _assert_forged_torque_at_most_one_tick(where: str, applied, lo: float, hi: float) -> int:
    """hw/README.md, "What the protocol promises": a forged command is never applied in a tick with a
    genuine one; alone in a tick (the genuine one late) it may be applied for that one tick, one slew
    step from the torque before, and the next tick is zero (the late genuine frame latches the rig).
    So every value outside the genuine commands' range [lo, hi] must be such an isolated tick.
    Returns how many there were."""
    applied = np.asarray(applied, dtype=float)
    out = np.flatnonzero((applied < lo) | (applied > hi))
    for i in out:
        before = applied[i - 1] if i > 0 else 0.0
        after = applied[i + 1] if i + 1 < len(applied) else math.nan
        assert (i - 1) not in out and (i + 1) not in out, f"{where}: forged torque in ticks {out.tolist()}, not one"
        assert abs(applied[i] - before) <= SLEW_STEP_NM + TORQUE_RESOLUTION_NM, (
            f"{where}: {before:+.2f} -> {applied[i]:+.2f} N*m in one tick, beyond the slew step {SLEW_STEP_NM} N*m")
        assert after == 0.0, f"{where}: {applied[i]:+.2f} N*m outside the genuine commands, then {after:+.2f}, not 0"
    return len(out)


def _assert_applied_within_the_genuine_commands(run: Run, frames) -> None:
    """The rig applied nothing outside the genuine commands' range, except what the protocol's residual
    limit allows (:func:`_assert_forged_torque_at_most_one_tick`): from its own log (plant.csv), and from
    the MotorFeedback frames the independent listener recorded."""
    which = run.which
    lo, hi = _genuine_torque_bounds(frames)
    lo, hi = lo - TORQUE_RESOLUTION_NM, hi + TORQUE_RESOLUTION_NM
    applied = read_rows(run.plant_log / "plant.csv")["torque_applied_nm"]
    n_log = _assert_forged_torque_at_most_one_tick(f"[{which}] plant.csv (genuine commands {lo:+.2f}..{hi:+.2f} N*m)",
                                                   applied, lo, hi)
    fb = PROTO.layout("MotorFeedback")
    rig_fb = [_decoded(fb, m) for m in _frames(run.listener) if m.arbitration_id == MF_ID]
    rig_fb = [f.torque_applied_nm for f in rig_fb if f is not None]
    assert len(rig_fb) > 1000, f"[{which}] the listener recorded {len(rig_fb)} MotorFeedback frames"
    n_fb = _assert_forged_torque_at_most_one_tick(
        f"[{which}] listener MotorFeedback (genuine commands {lo:+.2f}..{hi:+.2f} N*m)", rig_fb, lo, hi)
    assert n_fb <= 1 and n_log <= 1, f"[{which}] forged torque in {n_log} ticks (plant.csv), {n_fb} (listener)"
    print(f"[{which}] applied (plant.csv / listener MotorFeedback) max {applied.max():.2f} / {max(rig_fb):.2f} "
          f"N*m, genuine commands up to {hi - TORQUE_RESOLUTION_NM:.2f} N*m")


def _assert_one_answer_per_genuine_frame(run: Run, mode: str, forged) -> None:
    """A reacting attacker answers each genuine frame it saw at most once, never its own echo: at every
    point of the listener's record of that ID, the forged frames so far are no more than the genuine
    ones since just before the first forged one (ATTACKER_BACKLOG_FRAMES: those it may have queued
    while it started).  An attacker answering its own echoes outruns the genuine rate many times over.
    ``forged(msg)`` tells the attacker's frames."""
    fid = REACTS_TO[mode]
    seq = [bool(forged(m)) for m in _frames(run.listener) if m.arbitration_id == fid]
    n = sum(seq)
    assert n > 0, f"[{run.which}] {mode}: no forged frame in the listener's BLF"
    start = max(0, seq.index(True) - ATTACKER_BACKLOG_FRAMES)
    n_forged = n_genuine = 0
    for is_forged in seq[start:]:
        if is_forged:
            n_forged += 1
            assert n_forged <= n_genuine, (
                f"[{run.which}] {mode}: {n_forged} forged frames for {n_genuine} genuine ones ({run.report})")
        else:
            n_genuine += 1
    print(f"[{run.which}] {mode}: the attacker sent {run.report['sent']} frames ({n} recorded), ignored "
          f"{run.report['echoes']} of its own echoes")


def _assert_no_torque_asked_after(run: Run, ours: set[bytes], first_forged) -> None:
    """The simulator: after the first forged frame in the listener's record, at most the command of
    the tick in flight (decided before that frame arrived) carries enable=1 (a frame count of the
    independent record, not a duration: a busy machine may delay a send, not the decision)."""
    layout = PROTO.layout("MotorCommand")
    frames = _frames(run.listener)
    i0 = next(i for i, m in enumerate(frames) if first_forged(m))
    enabled = []
    for m in frames[i0 + 1:]:
        if m.arbitration_id == MC_ID and bytes(m.data) in ours:
            f = _decoded(layout, m)
            if f is None or f.enable:
                enabled.append(m.timestamp - frames[i0].timestamp)
    assert len(enabled) <= IN_FLIGHT_TICKS, (
        f"[{run.which}] enable=1 sent {len(enabled)} times after the first forged frame (at +{enabled} s)")


@pytest.mark.parametrize("mode,torque,causes,rig_faults", [
    ("foreign", -150.0, ("foreign sender",), {"second_sender", "over_torque"}),
    ("foreign", 100.0, ("foreign sender",), {"second_sender"}),
    ("hijack", 100.0, ("foreign sender",), {"second_sender"}),
    ("flood", 0.0, ("foreign sender",), {"second_sender", "bad_frame"}),
])
def test_a_second_motor_command_sender_never_drives_the_pedal(bus, tmp_path, mode, torque, causes, rig_faults):
    run = _run_attack(bus, tmp_path, mode, torque)
    which, rc, err, out, plant_log, stats, report = run
    line = _one_line(err)
    assert rc == 2 and any(c in line for c in causes), f"[{which}] {mode}: exit {rc}: {line}"
    # the rig: never the attacker's torque, never more than the small pull limit toward the floor
    applied = read_rows(plant_log / "plant.csv")["torque_applied_nm"]
    if torque != 0.0:
        assert not np.any(np.abs(applied - torque) < 0.01), f"[{which}] {mode}: the attacker's torque was applied"
    assert applied.min() >= -PULL_LIMIT_NM - 1e-9, f"[{which}] {mode}: pulled {applied.min()} N*m"
    assert rig_faults & set(stats["faults"]), f"[{which}] {mode}: rig faults {stats['faults']}"
    # the simulator: from one period after the attacker's first frame, only disable frames (BLF bus times)
    frames = _frames(out / "trial.blf")
    ours = {bytes(m.data) for m in frames if m.arbitration_id == MC_ID and not m.is_rx}
    foreign = [m.timestamp for m in frames if m.arbitration_id == MC_ID and m.is_rx and bytes(m.data) not in ours]
    assert foreign, f"[{which}] {mode}: no foreign frame in the BLF"
    _assert_no_torque_asked_after(run, ours, lambda m: m.arbitration_id == MC_ID and bytes(m.data) not in ours)
    end = read_events(out / "trial.jsonl")[-1]
    assert end["event"] == "end" and end["outcome"] == "aborted", f"[{which}] {end}"
    # the rig: never anything the genuine commands did not ask for, not even one slewed tick
    _assert_applied_within_the_genuine_commands(run, frames)
    if mode in REACTS_TO:
        _assert_one_answer_per_genuine_frame(run, mode, lambda m: bytes(m.data) not in ours)


def _is_spoofed_pedal_state(m) -> bool:
    if m.arbitration_id != PS_ID:
        return False
    f = _decoded(PROTO.layout("PedalState"), m)
    return f is not None and abs(f.stroke_m - SPOOF_STROKE_M) < STROKE_MATCH_M


def test_a_spoofed_pedal_state_stops_the_torque(bus, tmp_path):
    run = _run_attack(bus, tmp_path, "pedal", 0.0)
    which, rc, err, out, _, stats, report = run
    line = _one_line(err)
    assert rc == 2 and ("second rig sender" in line or "implausible stroke" in line), f"[{which}] {line}"
    frames = _frames(out / "trial.blf")
    assert any(_is_spoofed_pedal_state(m) and m.is_rx for m in frames), f"[{which}] no spoofed PedalState in the BLF"
    ours = {bytes(m.data) for m in frames if m.arbitration_id == MC_ID and not m.is_rx}
    _assert_no_torque_asked_after(run, ours, _is_spoofed_pedal_state)
    d = read_rows(out / "trial.csv")
    assert d["motor_torque_nm"].max() < CFG.controller.max_torque_nm, f"[{which}] the spoof was believed"
    # the rig too: a PedalState it did not send is a second sender on its own ID (detail 0x011)
    assert "second_sender" in stats["faults"], f"[{which}] rig faults {stats['faults']}"
    _assert_applied_within_the_genuine_commands(run, frames)
    _assert_one_answer_per_genuine_frame(run, "pedal", _is_spoofed_pedal_state)


def test_a_second_simulator_on_the_same_rig_is_refused(bus, tmp_path):
    which, rig = bus
    first = _start_trial(rig, tmp_path / "a", with_plant=True)
    second = None
    try:
        wait_for_event(tmp_path / "a" / "trial.jsonl", "armed", 30)
        time.sleep(ATTACK_AFTER_S)
        second = _start_trial(rig, tmp_path / "b")
        _, err_b = second.communicate(timeout=TRIAL_TIMEOUT_S)
        _, err_a = first.communicate(timeout=TRIAL_TIMEOUT_S)
    finally:
        _stop(first)
        if second is not None:
            _stop(second)
    line_b = _one_line(err_b)
    assert second.returncode == 2 and ("foreign sender" in line_b or "session" in line_b), f"[{which}] {line_b}"
    # the first one must not go on driving a rig that someone else is talking to
    line_a = _one_line(err_a)
    assert first.returncode == 2 and "foreign sender" in line_a, f"[{which}] {line_a}"


def test_a_dbc_of_another_protocol_version_is_refused_before_arming(bus, tmp_path):
    which, rig = bus
    dbc = tmp_path / "pedal_rig.dbc"
    text = DBC_PATH.read_text()
    dbc.write_text(text.replace(f'VERSION "{PROTO.version}"', f'VERSION "{PROTO.version + 1}"'))
    cfg = yaml.safe_load(rig.read_text())
    cfg["dbc"] = str(dbc)
    edited = tmp_path / "rig-edited.yaml"
    edited.write_text(yaml.safe_dump(cfg))
    plant = _start_plant(rig)  # the rig speaks the packaged DBC
    out = tmp_path / "t"
    try:
        trial = subprocess.run(bbw("trial", "--model", "2", "--situation", "gentle-dry", "--rig", str(edited),
                                   "--out", str(out), "--quiet", "--display", "off"),
                               capture_output=True, text=True, timeout=TRIAL_TIMEOUT_S, cwd=REPO_ROOT)
    finally:
        _stop(plant)
    line = _one_line(trial.stderr)
    assert trial.returncode == 2 and "protocol version" in line, f"[{which}] {line}"
    frames = _frames(out / "trial.blf")
    assert not [f for _, f in _our_commands_after(frames, 0.0) if f is None or f.enable], f"[{which}] armed anyway"
