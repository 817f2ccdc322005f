"""Each attack on the CI bus, between processes: a third process (tests/support/attacker.py) against a
simulator (`bbw-sim trial --rig`) and the virtual plant (`bbw-sim plant`).

Measured from outside the code under test: what the rig applied is the plant's own log of the
torque it fed to the mechanics (plant.csv) and the MotorFeedback frames the independent listener
(tests/support/buswatch.py) recorded; which frames were forged is the attacker's own record of what it
sent, never the simulator's BLF; when the simulator stopped commanding torque is counted in its
MotorCommands after the first forged frame in the listener's record, never read from the
simulator's own decision.  The torque the rig applied is bounded by the genuine commands: the
forged command is never applied, not even for one tick (rig rule R1b).  Under CI=true nothing
here skips.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from attacker import SPOOF_STROKE_M
from buswatch import MOTOR_COMMAND_ID, MOTOR_FEEDBACK_ID, PEDAL_STATE_ID, Frames, Listener, on_bus
from conftest import DBC_PATH, REPO_ROOT
from test_rig_loop import TRIAL_TIMEOUT_S, _start_plant, _start_trial, _stop, bbw, wait_for_event

from bbw_sim.config import load_config
from bbw_sim.io.events import read_events
from bbw_sim.io.triallog import read_rows
from bbw_sim.rig.protocol import NODE_RIG, RigProtocol

CFG = load_config(rig="ci")
PERIOD_S = CFG.dt
ATTACK_AFTER_S = 2.0  # s of trial before the attack (the lead car has not braked yet)
ATTACK_S = 1.5  # s the attacker keeps at it
PULL_LIMIT_NM = CFG.plant.pull_limit_nm
PROTOCOL_VERSION = RigProtocol.from_dbc(DBC_PATH, node=NODE_RIG).version
TORQUE_RESOLUTION_NM = 0.01  # N*m, the DBC's scaling of the torque signals
#: the frame ID each reacting attacker answers (at most one forged frame per genuine one)
REACTS_TO = {"hijack": MOTOR_COMMAND_ID, "pedal": PEDAL_STATE_ID}
ATTACKER_BACKLOG_FRAMES = 100  # genuine frames a reacting attacker may have queued before its first answer
#: enable=1 MotorCommands of the simulator after the first forged frame on the bus: the command of the
#: tick that had read the bus before that frame arrived; the next tick reads it and stops
IN_FLIGHT_TICKS = 1
#: N*m, the most the rig's torque may move in one tick (plant.yaml max_slew_nm_per_s x the tick)
SLEW_STEP_NM = CFG.plant.max_slew_nm_per_s * PERIOD_S
STROKE_MATCH_M = 1e-6  # m, a recorded stroke equal to the attacker's
MIN_FEEDBACK_FRAMES = 1000  # MotorFeedback frames the listener must have recorded (1 s of the rig's ticks)


def _attack(rig: Path, mode: str, torque: float, record: Path) -> subprocess.Popen:
    return subprocess.Popen(
        on_bus(
            sys.executable,
            str(REPO_ROOT / "tests" / "support" / "attacker.py"),
            mode,
            str(rig),
            str(ATTACK_S),
            str(torque),
            str(record),
        ),
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _one_line(err: str) -> str:
    ours = [ln for ln in err.strip().splitlines() if not ln.startswith("ci-bus:")]
    assert len(ours) == 1 and "Traceback" not in err, err
    return ours[0]


class Run:
    """One attack: the simulator's exit, the plant's log and stats, and the bus as the listener saw it,
    with the attacker's frames in it told apart by the attacker's own record."""

    def __init__(self, which, rc, err, out, plant_log, stats, report, frames: Frames, sent) -> None:
        self.which, self.rc, self.err, self.out, self.plant_log = which, rc, err, out, plant_log
        self.stats, self.report, self.frames = stats, report, frames
        self.forged = frames.sent_by(sent)  # record positions of the attacker's frames

    def is_forged(self, f) -> bool:
        return f.index in self.forged

    def genuine(self, f) -> bool:
        return f.index not in self.forged

    def first_forged(self, frame_id: int):
        return self.frames.first(lambda f: f.frame_id == frame_id and self.is_forged(f))


def _run_attack(bus, tmp_path, mode: str, torque: float) -> Run:
    which, rig = bus
    plant_log = tmp_path / "plant"
    stats = tmp_path / "plant-stats.json"
    record = tmp_path / "attacker.json"
    out = tmp_path / "t"
    plant = trial = att = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            plant = subprocess.Popen(
                bbw(
                    "plant",
                    "--rig",
                    str(rig),
                    "--model",
                    "2",
                    "--seed",
                    "1",
                    "--log-dir",
                    str(plant_log),
                    "--stats",
                    str(stats),
                ),
                cwd=REPO_ROOT,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )
            trial = _start_trial(rig, out)
            wait_for_event(out / "trial.jsonl", "armed", TRIAL_TIMEOUT_S)
            time.sleep(ATTACK_AFTER_S)
            att = _attack(rig, mode, torque, record)
            _, err = trial.communicate(timeout=TRIAL_TIMEOUT_S)
            aout, aerr = att.communicate(timeout=60)
        finally:
            for proc in (trial, att, plant):
                _stop(proc)
        frames = listener.stop()
    report = json.loads(aout.strip().splitlines()[-1]) if aout.strip() else {"error": aerr}
    assert "error" not in report, f"[{which}] attacker: {report}"
    sent = [(i, bytes.fromhex(d)) for i, d in json.loads(record.read_text())]
    assert len(sent) == report["sent"], f"[{which}] the attacker's record holds {len(sent)} of {report['sent']} frames"
    return Run(which, trial.returncode, err, out, plant_log, json.loads(stats.read_text()), report, frames, sent)


def _genuine_torque_bounds(run: Run) -> tuple[float, float]:
    """N*m, the least and most torque of the genuine enable=1 MotorCommands on the bus (0 included)."""
    cmds = [f["torque_nm"] for f in run.frames.of(MOTOR_COMMAND_ID) if run.genuine(f) and f["enable"] == 1]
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
            f"{where}: {before:+.2f} -> {applied[i]:+.2f} N*m in one tick, beyond the slew step {SLEW_STEP_NM} N*m"
        )
        assert after == 0.0, f"{where}: {applied[i]:+.2f} N*m outside the genuine commands, then {after:+.2f}, not 0"
    return len(out)


def _assert_applied_within_the_genuine_commands(run: Run) -> None:
    """The rig applied nothing outside the genuine commands' range, except what the protocol's residual
    limit allows (:func:`_assert_forged_torque_at_most_one_tick`): from its own log (plant.csv), and from
    the MotorFeedback frames the independent listener recorded."""
    which = run.which
    lo, hi = _genuine_torque_bounds(run)
    lo, hi = lo - TORQUE_RESOLUTION_NM, hi + TORQUE_RESOLUTION_NM
    applied = read_rows(run.plant_log / "plant.csv")["torque_applied_nm"]
    n_log = _assert_forged_torque_at_most_one_tick(
        f"[{which}] plant.csv (genuine commands {lo:+.2f}..{hi:+.2f} N*m)", applied, lo, hi
    )
    rig_fb = [f["torque_applied_nm"] for f in run.frames.of(MOTOR_FEEDBACK_ID)]
    rig_fb = [tq for tq in rig_fb if tq is not None]
    assert len(rig_fb) > MIN_FEEDBACK_FRAMES, f"[{which}] the listener recorded {len(rig_fb)} MotorFeedback frames"
    n_fb = _assert_forged_torque_at_most_one_tick(
        f"[{which}] listener MotorFeedback (genuine commands {lo:+.2f}..{hi:+.2f} N*m)", rig_fb, lo, hi
    )
    assert n_fb <= 1 and n_log <= 1, f"[{which}] forged torque in {n_log} ticks (plant.csv), {n_fb} (listener)"
    print(
        f"[{which}] applied (plant.csv / listener MotorFeedback) max {applied.max():.2f} / {max(rig_fb):.2f} "
        f"N*m, genuine commands up to {hi - TORQUE_RESOLUTION_NM:.2f} N*m"
    )


def _assert_one_answer_per_genuine_frame(run: Run, mode: str) -> None:
    """A reacting attacker answers each genuine frame it saw at most once, never its own echo: at every
    point of the listener's record of that ID, the forged frames so far are no more than the genuine
    ones since just before the first forged one (ATTACKER_BACKLOG_FRAMES: those it may have queued
    while it started).  An attacker answering its own echoes outruns the genuine rate many times over."""
    seq = [run.is_forged(f) for f in run.frames.of(REACTS_TO[mode])]
    n = sum(seq)
    assert n > 0, f"[{run.which}] {mode}: the listener recorded none of the attacker's frames"
    start = max(0, seq.index(True) - ATTACKER_BACKLOG_FRAMES)
    n_forged = n_genuine = 0
    for is_forged in seq[start:]:
        if is_forged:
            n_forged += 1
            assert n_forged <= n_genuine, (
                f"[{run.which}] {mode}: {n_forged} forged frames for {n_genuine} genuine ones ({run.report})"
            )
        else:
            n_genuine += 1
    print(
        f"[{run.which}] {mode}: the attacker sent {run.report['sent']} frames ({n} recorded), ignored "
        f"{run.report['echoes']} of its own echoes"
    )


def _assert_no_torque_asked_after(run: Run, first_forged) -> None:
    """The simulator: after the first forged frame in the listener's record, at most IN_FLIGHT_TICKS
    of its MotorCommands carry enable=1 (a frame count of the independent record, the attacker's
    frames left out by its own record, one the listener missed counted as enable=1)."""
    assert first_forged is not None, f"[{run.which}] the listener recorded none of the attacker's frames"
    stop = run.frames.stop_after(first_forged.index, keep=run.genuine)
    assert stop.until_off <= IN_FLIGHT_TICKS, (
        f"[{run.which}] after the first forged frame (record #{first_forged.index}), more than {IN_FLIGHT_TICKS} "
        f"enable=1: {stop}"
    )
    assert stop.commands > stop.until_off and stop.shutdown_follows, (
        f"[{run.which}] no disable frame then shutdown: {stop}"
    )


@pytest.mark.parametrize(
    "mode,torque,causes,rig_faults",
    [
        ("foreign", -150.0, ("foreign sender",), {"second_sender", "over_torque"}),
        ("foreign", 100.0, ("foreign sender",), {"second_sender"}),
        ("hijack", 100.0, ("foreign sender",), {"second_sender"}),
        ("flood", 0.0, ("foreign sender",), {"second_sender", "bad_frame"}),
    ],
)
def test_a_second_motor_command_sender_never_drives_the_pedal(bus, tmp_path, mode, torque, causes, rig_faults):
    run = _run_attack(bus, tmp_path, mode, torque)
    which, rc, err, plant_log, stats = run.which, run.rc, run.err, run.plant_log, run.stats
    line = _one_line(err)
    assert rc == 2 and any(c in line for c in causes), f"[{which}] {mode}: exit {rc}: {line}"
    # the rig: never anything the genuine commands did not ask for, not even one slewed tick
    _assert_applied_within_the_genuine_commands(run)
    # so never the attacker's torque, never more than the small pull limit toward the floor
    applied = read_rows(plant_log / "plant.csv")["torque_applied_nm"]
    if torque != 0.0:
        assert not np.any(np.abs(applied - torque) < 0.01), f"[{which}] {mode}: the attacker's torque was applied"
    assert applied.min() >= -PULL_LIMIT_NM - 1e-9, f"[{which}] {mode}: pulled {applied.min()} N*m"
    assert rig_faults & set(stats["faults"]), f"[{which}] {mode}: rig faults {stats['faults']}"
    # the simulator: after the attacker's first frame on the bus, only the tick in flight may ask for torque
    _assert_no_torque_asked_after(run, run.first_forged(MOTOR_COMMAND_ID))
    end = read_events(run.out / "trial.jsonl")[-1]
    assert end["event"] == "end" and end["outcome"] == "aborted", f"[{which}] {end}"
    if mode in REACTS_TO:
        _assert_one_answer_per_genuine_frame(run, mode)


def _is_spoofed_pedal_state(f) -> bool:
    return (
        f.frame_id == PEDAL_STATE_ID
        and f["stroke_m"] is not None
        and abs(f["stroke_m"] - SPOOF_STROKE_M) < STROKE_MATCH_M
    )


def test_a_spoofed_pedal_state_stops_the_torque(bus, tmp_path):
    run = _run_attack(bus, tmp_path, "pedal", 0.0)
    which, rc, err, stats = run.which, run.rc, run.err, run.stats
    line = _one_line(err)
    assert rc == 2 and ("second rig sender" in line or "implausible stroke" in line), f"[{which}] {line}"
    first = run.first_forged(PEDAL_STATE_ID)
    assert first is not None and _is_spoofed_pedal_state(first), f"[{which}] no spoofed PedalState on the bus: {first}"
    _assert_no_torque_asked_after(run, first)
    # the spoof was not believed: no genuine command on the bus asked for the torque a 100 mm stroke would
    genuine = [f["torque_nm"] for f in run.frames.of(MOTOR_COMMAND_ID) if run.genuine(f) and f["enable"] == 1]
    assert genuine and max(genuine) < CFG.controller.max_torque_nm, f"[{which}] the spoof was believed: {max(genuine)}"
    # the rig too: a PedalState it did not send is a second sender on its own ID (detail 0x011)
    assert "second_sender" in stats["faults"], f"[{which}] rig faults {stats['faults']}"
    _assert_applied_within_the_genuine_commands(run)
    _assert_one_answer_per_genuine_frame(run, "pedal")


def test_a_second_simulator_on_the_same_rig_is_refused(bus, tmp_path):
    """A second simulator started on a rig another one drives: both stop (exit 2, one line), and on
    the bus the first asks for torque in at most IN_FLIGHT_TICKS commands after the second's first
    frame (the two told apart by the session each command carries)."""
    which, rig = bus
    first = second = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            first = _start_trial(rig, tmp_path / "a", with_plant=True)
            wait_for_event(tmp_path / "a" / "trial.jsonl", "armed", TRIAL_TIMEOUT_S)
            time.sleep(ATTACK_AFTER_S)
            second = _start_trial(rig, tmp_path / "b")
            _, err_b = second.communicate(timeout=TRIAL_TIMEOUT_S)
            _, err_a = first.communicate(timeout=TRIAL_TIMEOUT_S)
        finally:
            _stop(first)
            _stop(second)
        frames = listener.stop()
    line_b = _one_line(err_b)
    assert second.returncode == 2 and ("foreign sender" in line_b or "session" in line_b), f"[{which}] {line_b}"
    on = frames.first(lambda f: f.frame_id == MOTOR_COMMAND_ID and f["enable"] == 1)
    assert on is not None, f"[{which}] the first simulator never drove the rig"
    session = on["session"]
    other = frames.first(lambda f: f.frame_id == MOTOR_COMMAND_ID and f["session"] != session)
    assert other is not None, f"[{which}] no MotorCommand of the second simulator on the bus"
    stop = frames.stop_after(other.index, keep=lambda f: f["session"] == session)
    assert not any(frames.commands_after(-1, keep=lambda f: f["session"] != session)), (
        f"[{which}] the second simulator sent enable=1"
    )
    # the first one must not go on driving a rig that someone else is talking to
    assert stop.until_off <= IN_FLIGHT_TICKS and stop.shutdown_follows, (
        f"[{which}] the first simulator after the second's first frame (bound {IN_FLIGHT_TICKS} enable=1): {stop}"
    )
    line_a = _one_line(err_a)
    assert first.returncode == 2 and "foreign sender" in line_a, f"[{which}] exit {first.returncode}: {line_a}"


def test_a_dbc_of_another_protocol_version_is_refused_before_arming(bus, tmp_path):
    which, rig = bus
    dbc = tmp_path / "pedal_rig.dbc"
    text = DBC_PATH.read_text()
    dbc.write_text(text.replace(f'VERSION "{PROTOCOL_VERSION}"', f'VERSION "{PROTOCOL_VERSION + 1}"'))
    cfg = yaml.safe_load(rig.read_text())
    cfg["dbc"] = str(dbc)
    edited = tmp_path / "rig-edited.yaml"
    edited.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "t"
    plant = None
    with Listener(rig, tmp_path / "listener.json") as listener:
        try:
            plant = _start_plant(rig)  # the rig speaks the packaged DBC
            trial = subprocess.run(
                bbw(
                    "trial",
                    "--model",
                    "2",
                    "--situation",
                    "gentle-dry",
                    "--rig",
                    str(edited),
                    "--out",
                    str(out),
                    "--quiet",
                    "--display",
                    "off",
                ),
                capture_output=True,
                text=True,
                timeout=TRIAL_TIMEOUT_S,
                cwd=REPO_ROOT,
            )
        finally:
            _stop(plant)
        frames = listener.stop()
    cmds = frames.commands_after(-1)
    assert cmds and not any(cmds), f"[{which}] armed anyway: {cmds.count(True)} enable=1 (or missed) of {len(cmds)}"
    line = _one_line(trial.stderr)
    assert trial.returncode == 2 and "protocol version" in line, f"[{which}] {line}"
