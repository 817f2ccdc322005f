"""What a live trial logs, checked against sources outside the simulator.

One trial of the real CLI on the CI bus against a separate ``bbw-sim plant`` that keeps its own
log (plant.csv: the torque it applied, as the rig's side), with the simulator stopped (SIGSTOP)
for a while before the lead car brakes, then run to its end (an emergency stop):

* the ``trial`` event's ``dbc_sha256`` is the SHA-256 of the DBC file's bytes (hashlib here);
* ``wall_s`` rises strictly, and jumps by at least the time the process was stopped, at the
  row the ``stall`` event names (whose gap is at least that long too);
* ``torque_applied_nm`` is the plant's applied torque as the plant logged it: the sequence of
  values the simulator logged is, to the DBC's resolution, a subsequence of the plant's.
"""

from __future__ import annotations

import hashlib
import signal
import time

import numpy as np
from buswatch import MOTOR_FEEDBACK_ID, dbc
from conftest import DBC_PATH
from test_rig_exits import bbw, finish, has_event, popen, wait_for

from bbw_sim.io.events import read_events
from bbw_sim.io.triallog import read_rows

RUN_BEFORE_STOP_S = 1.0  # s of trial before SIGSTOP
STOP_S = 0.3  # s the simulator is stopped (at least: the test sleeps this long between STOP and CONT)
TRIAL_TIMEOUT_S = 120.0  # s, for the trial to run to its end after SIGCONT (about 10 s of trial on a quiet machine)
MIN_TORQUE_CHANGES = 50  # distinct applied torques the trial must have seen (the pedal was rendering)
#: an emergency stop: the driver brakes hard, so the applied torque varies widely
EMERGENCY_ARGS = ("--model", "2", "--situation", "emergency-dry", "--seed", "1", "--quiet", "--display", "off")
MIN_PEAK_TORQUE_NM = 0.5  # N*m, the same: the plant pushed back at some point


def _collapsed(x: np.ndarray) -> np.ndarray:
    """``x`` without its consecutive repeats."""
    if x.size == 0:
        return x
    return x[np.r_[True, np.diff(x) != 0]]


def _is_subsequence(small: np.ndarray, big: np.ndarray, tol: float) -> tuple[bool, int]:
    """True if every value of ``small`` matches (within ``tol``), in order, a value of ``big``; and how
    many of ``small`` matched (greedy earliest matching: it finds a match whenever one exists)."""
    j = 0
    for i, v in enumerate(small):
        while j < big.size and abs(big[j] - v) > tol:
            j += 1
        if j == big.size:
            return False, i
        j += 1
    return True, small.size


def test_the_live_log_has_the_dbc_hash_the_wall_clock_the_applied_torque_and_the_stall(bus, tmp_path):
    which, rig = bus
    out, plant_dir = tmp_path / "t", tmp_path / "plant"
    plant = trial = None
    try:
        plant = popen(bbw("plant", "--rig", str(rig), "--model", "2", "--seed", "1", "--log-dir", str(plant_dir)))
        trial = popen(bbw("trial", *EMERGENCY_ARGS, "--rig", str(rig), "--out", str(out)))
        wait_for(lambda: has_event(out / "trial.jsonl", "armed"), f"[{which}] the trial did not arm")
        time.sleep(RUN_BEFORE_STOP_S)
        trial.send_signal(signal.SIGSTOP)
        time.sleep(STOP_S)
        trial.send_signal(signal.SIGCONT)
        _, err = trial.communicate(timeout=TRIAL_TIMEOUT_S)  # to the trial's end: the driver brakes hard
    finally:
        if trial is not None and trial.poll() is None:
            trial.send_signal(signal.SIGCONT)
        finish(trial)
        _, plant_err = finish(plant)
    assert trial.returncode == 0, f"[{which}] {err}"
    ev = read_events(out / "trial.jsonl")
    # the DBC the run used, by its bytes
    assert ev[0]["event"] == "trial" and ev[0]["dbc_sha256"] == hashlib.sha256(DBC_PATH.read_bytes()).hexdigest(), (
        f"[{which}] {ev[0].get('dbc')} {ev[0].get('dbc_sha256')}"
    )
    rows = read_rows(out / "trial.csv")
    t, wall = rows["t_s"], rows["wall_s"]
    assert np.all(np.isfinite(wall)) and np.all(np.diff(wall) > 0), f"[{which}] wall_s is not strictly increasing"
    # the stop: a stall event at least STOP_S long, and wall_s jumps that much at the row it names
    stalls = [e for e in ev if e["event"] == "stall" and e["gap_s"] >= STOP_S]
    assert stalls, f"[{which}] no stall event of >= {STOP_S} s: {[e for e in ev if e['event'] == 'stall']}"
    st = max(stalls, key=lambda e: e["gap_s"])  # ours (a loaded VM may add shorter ones)
    k = int(np.argmin(np.abs(t - st["t_s"])))
    assert abs(t[k] - st["t_s"]) < 1e-6 and k > 0, f"[{which}] no row at the stall's t_s {st['t_s']}"
    assert wall[k] - wall[k - 1] >= STOP_S, f"[{which}] wall_s step at the stall {wall[k] - wall[k - 1]:.4f} s"
    assert np.diff(t)[k - 1] < 2 * (t[1] - t[0]), f"[{which}] the trial clock jumped with the stall"
    # the applied torque, against the plant's own log
    plant_rows = read_rows(plant_dir / "plant.csv")
    lsb = dbc().get_message_by_frame_id(MOTOR_FEEDBACK_ID).get_signal_by_name("torque_applied_nm").scale
    ours = rows["torque_applied_nm"]
    ours = _collapsed(ours[np.isfinite(ours)])
    theirs = _collapsed(plant_rows["torque_applied_nm"])
    assert ours.size >= MIN_TORQUE_CHANGES and np.abs(ours).max() >= MIN_PEAK_TORQUE_NM, (
        f"[{which}] the trial saw too little torque to compare ({ours.size} values, peak {np.abs(ours).max()})"
    )
    ok, matched = _is_subsequence(ours, theirs, lsb)
    assert ok, (
        f"[{which}] torque_applied_nm value {matched} ({ours[matched]:.3f} N*m) is not, in order, a torque "
        f"the plant logged applying"
    )
    assert not _is_subsequence(ours[::-1], theirs, lsb)[0], f"[{which}] the comparison cannot tell the order apart"
    print(
        f"[{which}] dbc_sha256 ok; wall_s step {wall[k] - wall[k - 1]:.3f} s at the {st['gap_s']:.3f} s stall; "
        f"{ours.size} applied torques all in the plant's log, in order"
    )
