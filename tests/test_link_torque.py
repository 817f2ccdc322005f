"""The simulator's check of the torque the rig reports (MotorFeedback), against a rig that fails on purpose.

The simulator's link and the virtual rig run in one process with every frame handed over
(tests/inproc.py); the rig's faults are the plant's own ``--inject`` kinds (bbw_sim/rig/faults.py).
What the rig applies is read from the rig (``Pair.applied``), what the simulator decided from the
MotorCommand frames it sent (``Pair.sent``), decoded with the rig's codec: never the link's own state.
"""

from __future__ import annotations

import numpy as np
import pytest

from bbw_sim.errors import UserError
from bbw_sim.rig.faults import Injection, parse_injections
from bbw_sim.run.live.link import HOLD_TICKS, TORQUE_MISMATCH_TICKS
from bbw_sim.trial import TrialSpec

from inproc import CFG, DT, Pair

#: An emergency trial (the simulated driver 0 reaches for the pedal at about 9.0 s of trial time)
EMERGENCY = TrialSpec(4, "emergency-dry", 0)
#: s, trial time in the emergency application: the torque is above 40 N*m and climbing to its peak
#: (about 64 N*m at 9.09 s), then it falls back to about 33 N*m as the pedal settles
DURING_THE_REACH_S = 9.05
TRIAL_TICKS = 12_000  # ticks to run at most: the reach and its aftermath (12 s of trial)
TOLERANCE_NM = CFG.controller.torque_tolerance_nm
LAG_TICKS = int(np.ceil(CFG.controller.torque_lag_s / DT - 1e-9))
#: MotorCommands with enable=1 after the first one more than the tolerance from a stuck torque: the
#: report naming that command still has the commands of the lag window before it inside the band; the
#: next TORQUE_MISMATCH_TICKS reports are mismatches, each read before the tick's command is sent, and
#: the command after the last of them is enable=0
STUCK_DETECTION_COMMANDS = LAG_TICKS + TORQUE_MISMATCH_TICKS - 1


def _run(p: Pair, ticks: int = TRIAL_TICKS) -> None:
    """Run the pair with the VisualCue the rig's simulated driver brakes on, until the simulator's link
    is fatal or ``ticks`` have passed."""
    while p.k < ticks and p.sim.fatal is None:
        if p.k % CFG.display_every == 0:
            p.to_rig.append(p.sim.cue())
        p.tick()
    for _ in range(5):  # a few ticks more: the commands after the decision
        p.tick()


def _commands(p: Pair) -> list:
    rx = p.rig_proto.receiver()
    return [rx.decode(m) for m in p.sent]


def _onset_tick(p: Pair, at_s: float) -> int:
    """The tick in which a fault injected at trial time ``at_s`` acted first (the rig's first trial began
    at tick 0 in the pair)."""
    assert p.rig.first_t0 == 0.0
    return int(round(at_s / DT))


def test_a_drive_stuck_at_its_torque_is_a_torque_mismatch_within_the_stated_commands():
    """The rig's torque sticks at what it applies in the middle of an emergency application while the
    simulator's commands climb to the peak and fall back: a torque_mismatch, and within
    STUCK_DETECTION_COMMANDS MotorCommands of the first command more than the tolerance away from it
    every command is enable=0; then the rig's own torque is zero."""
    p = Pair(EMERGENCY, injections=(Injection("torque-stuck", DURING_THE_REACH_S),))
    _run(p)
    k0 = _onset_tick(p, DURING_THE_REACH_S)
    stuck = p.applied[k0]
    assert stuck > 40.0, f"the torque stuck at {stuck} N*m: not in the reach"
    assert p.sim.fatal == "torque_mismatch", (p.sim.fault_log, p.sim.fatal_detail)
    cmds = _commands(p)
    # the commands of the ticks from the onset on, against the stuck torque
    beyond = next(k for k in range(k0, len(cmds)) if abs(cmds[k].torque_nm - stuck) > TOLERANCE_NM)
    enabled_after = [k for k in range(beyond + 1, len(cmds)) if cmds[k].enable]
    assert len(enabled_after) <= STUCK_DETECTION_COMMANDS, (
        f"{len(enabled_after)} enable=1 commands after the first beyond the tolerance (tick {beyond})")
    off = beyond + 1 + len(enabled_after)
    assert not any(c.enable for c in cmds[off:]), "enable=1 came back"
    assert p.applied[-1] == 0.0, "the rig's torque after the disable frames"
    print(f"stuck at {stuck:.2f} N*m from tick {k0}; first command beyond {TOLERANCE_NM} N*m at tick {beyond}; "
          f"{len(enabled_after)} enable=1 commands after it (bound {STUCK_DETECTION_COMMANDS})")


def test_the_same_trial_without_the_fault_has_no_mismatch():
    """The control for the test above: the same emergency application and its aftermath, rendered by a
    rig that works, raise no fault at all."""
    p = Pair(EMERGENCY)
    _run(p)
    assert p.sim.fatal is None and p.sim.fault_log == [], p.sim.fault_log
    assert max(p.applied) > 60.0


def test_an_inverted_drive_is_a_torque_mismatch_within_the_mismatch_ticks():
    p = Pair(EMERGENCY, injections=(Injection("torque-inverted", DURING_THE_REACH_S),))
    _run(p)
    k0 = _onset_tick(p, DURING_THE_REACH_S)
    assert p.applied[k0] < -40.0, "the drive pulls the pedal down with the command's torque"
    assert p.sim.fatal == "torque_mismatch"
    cmds = _commands(p)
    enabled_after = [k for k in range(k0 + 1, len(cmds)) if cmds[k].enable]
    # the report of the onset tick is read in the next tick: it and TORQUE_MISMATCH_TICKS - 1 more are
    # mismatches, each before that tick's command; the command after the last is enable=0
    assert len(enabled_after) <= TORQUE_MISMATCH_TICKS, enabled_after
    assert np.all(np.array(p.applied[k0 + len(enabled_after) + 2:]) == 0.0)


@pytest.mark.parametrize("frames", [3, 8])
def test_missing_motor_feedback_zeroes_the_torque_while_it_lasts(frames):
    """No MotorFeedback for longer than the watchdog: motor_feedback_watchdog, enable=0 until it is back
    (a torque nobody reports is a torque nobody checks); a gap within the watchdog is nothing."""
    p = Pair(EMERGENCY, injections=(Injection("feedback-drop", DURING_THE_REACH_S, frames=frames),))
    _run(p, int(round(DURING_THE_REACH_S / DT)) + 200)
    watchdog_ticks = int(round(CFG.controller.watchdog_s / DT))
    cmds = _commands(p)
    k0 = _onset_tick(p, DURING_THE_REACH_S)
    off = [k for k in range(k0, k0 + frames + 50) if not cmds[k].enable]
    if frames <= watchdog_ticks:
        assert off == [] and p.sim.fault_log == [], p.sim.fault_log
        return
    assert p.sim.fault_log == ["motor_feedback_watchdog"], p.sim.fault_log
    # the last report before the gap was read in tick k0 (it was made in k0 - 1... the gap's first
    # missing one is k0's); its age passes the watchdog after watchdog_ticks more ticks
    assert off and off[0] - k0 <= watchdog_ticks + 1, (off[:3], k0)
    assert cmds[-1].enable and p.sim.fatal is None, "the trial goes on once MotorFeedback is back"


def test_a_hold_longer_than_a_rig_rule_1b_hold_while_the_commands_leave_is_a_mismatch():
    """A rig that keeps naming one command and its torque while ours move on: a genuine hold (two
    commands read in one period) lasts a tick or two; one that stays past HOLD_TICKS newer commands
    while those are more than the tolerance away is a mismatch."""
    p = Pair(EMERGENCY)
    _run(p, int(round(DURING_THE_REACH_S / DT)))
    encode = p.rig_proto.encode_motor_feedback
    frozen = {}

    def held(torque, counter, session):
        frozen.setdefault("fb", (torque, counter))
        return encode(frozen["fb"][0], frozen["fb"][1], session)

    p.rig_proto.encode_motor_feedback = held
    for _ in range(HOLD_TICKS + LAG_TICKS + TORQUE_MISMATCH_TICKS + 5):
        if p.k % CFG.display_every == 0:
            p.to_rig.append(p.sim.cue())
        p.tick()
    assert p.sim.fatal == "torque_mismatch", p.sim.fault_log


# --------------------------------------------------------------------------- the --inject syntax
def test_the_inject_option_reads_every_kind():
    got = parse_injections("torque-stuck@9.05,pedal-drop=8@3,pedal-drop=12ms@4,pedal-delay=10ms@5,"
                           "stroke-jump=20mm@6,force-offset=-50N@7,feedback-drop@8,estop@1.5")
    assert got == (Injection("torque-stuck", 9.05), Injection("pedal-drop", 3.0, frames=8),
                   Injection("pedal-drop", 4.0, duration_s=0.012), Injection("pedal-delay", 5.0, duration_s=0.01),
                   Injection("stroke-jump", 6.0, stroke_m=0.02), Injection("force-offset", 7.0, force_n=-50.0),
                   Injection("feedback-drop", 8.0), Injection("estop", 1.5))
    assert [i.text() for i in got][:3] == ["torque-stuck@9.05", "pedal-drop=8@3", "pedal-drop=12ms@4"]


@pytest.mark.parametrize("bad, why", [
    ("stuck@5", "unknown kind"), ("torque-stuck", "not KIND"), ("torque-stuck=3@5", "takes no value"),
    ("stroke-jump@5", "needs a value"), ("stroke-jump=20@5", "mm"), ("pedal-drop=2.5@5", "whole count"),
    ("pedal-drop=0@5", "positive"), ("estop@-1", "negative"), ("estop@soon", "seconds"),
    ("force-offset=nanN@5", "not a force"),
])
def test_a_bad_inject_option_is_one_line_naming_it(bad, why):
    with pytest.raises(UserError) as e:
        parse_injections(f"estop@1,{bad}")
    msg = str(e.value)
    assert "\n" not in msg and f"'{bad}'" in msg and why in msg, msg
