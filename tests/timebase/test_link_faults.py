"""The simulator's link against a rig that fails on purpose, in one process: each ``--inject`` kind.

The simulator's link and the virtual rig run in one process with every frame handed over
(tests/support/inproc.py); the rig's faults are the plant's own ``--inject`` kinds (bbw_sim/rig/faults.py).
What the rig applies is read from the rig (``Pair.applied``), what the simulator decided from the
MotorCommand frames it sent (``Pair.sent``), decoded with the rig's codec: never the link's own state.
"""

from __future__ import annotations

import numpy as np
import pytest
from inproc import CFG, DT, Pair

from bbw_sim.errors import UserError
from bbw_sim.rig.faults import Injection, parse_injections
from bbw_sim.rig.plant import PLANT_COLUMNS
from bbw_sim.timebase.live.link import PEDAL_STATE_ODD_FRAMES, TORQUE_MISMATCH_TICKS
from bbw_sim.trial import TrialSpec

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
        f"{len(enabled_after)} enable=1 commands after the first beyond the tolerance (tick {beyond})"
    )
    off = beyond + 1 + len(enabled_after)
    assert not any(c.enable for c in cmds[off:]), "enable=1 came back"
    assert p.applied[-1] == 0.0, "the rig's torque after the disable frames"
    print(
        f"stuck at {stuck:.2f} N*m from tick {k0}; first command beyond {TOLERANCE_NM} N*m at tick {beyond}; "
        f"{len(enabled_after)} enable=1 commands after it (bound {STUCK_DETECTION_COMMANDS})"
    )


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
    assert np.all(np.array(p.applied[k0 + len(enabled_after) + 2 :]) == 0.0)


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


HOLD_TOLERANCE_NM = CFG.controller.hold_tolerance_nm
HOLD_LIMIT_TICKS = 100  # ticks to run a frozen report: the reach moves the commands 10 N*m in about 40


def test_a_report_frozen_while_the_commands_leave_is_a_mismatch():
    """A rig that keeps naming one command and its torque while ours move on (a frozen MotorFeedback):
    a hold is allowed while our commands stay within the hold tolerance of it; once they have left it
    by more, each report is a mismatch, and TORQUE_MISMATCH_TICKS of them stop the run."""
    p = Pair(EMERGENCY)
    _run(p, int(round(DURING_THE_REACH_S / DT)))
    k0 = p.k
    encode = p.rig_proto.encode_motor_feedback
    frozen = {}

    def held(torque, counter, session):
        frozen.setdefault("fb", (torque, counter))
        return encode(frozen["fb"][0], frozen["fb"][1], session)

    p.rig_proto.encode_motor_feedback = held
    while p.sim.fatal is None and p.k < k0 + HOLD_LIMIT_TICKS:
        if p.k % CFG.display_every == 0:
            p.to_rig.append(p.sim.cue())
        p.tick()
    assert p.sim.fatal == "torque_mismatch", p.sim.fault_log
    cmds = _commands(p)
    torque = frozen["fb"][0]
    left = next(k for k in range(k0, len(cmds)) if abs(cmds[k].torque_nm - torque) > HOLD_TOLERANCE_NM)
    stop = next(k for k in range(k0, len(cmds)) if not cmds[k].enable)
    assert stop - left <= TORQUE_MISMATCH_TICKS + 1, (left, stop)
    print(
        f"frozen report {torque:.2f} N*m: the commands left it by {HOLD_TOLERANCE_NM} N*m at tick {left}, "
        f"disable at tick {stop}"
    )


class LatePair(Pair):
    """A loaded machine's rig: every other command of ours reaches it a period late, so it reads two
    commands in one period and none in the next, again and again (it holds, rig rule 2, all along)."""

    _late: list = []

    def tick(self, **kw) -> None:
        self._late, self.to_rig_late = self._late + self.to_rig_late, []  # not before the rig's step
        super().tick(**kw)

    def _sim_tick(self, now: float, sim_runs: bool, rig_reads: bool = False) -> None:
        late = rig_reads and self.k % 2 == 1
        if rig_reads and not late:  # the late one arrives with the next, after the rig's step
            for m in self._late:
                self.rig.receive(m, now + DT / 2, now + DT / 2)
            self._late = []
        super()._sim_tick(now, sim_runs, rig_reads=rig_reads and not late)


#: ticks of the two-and-none pattern: twice the 8-period hold seen on the CI bus under two CPU burners
LOADED_TICKS = 16
ABS_SETTLED_TICKS = 200  # ticks after the ABS engages: past its onset's step, in its pulsation


def test_a_long_hold_on_a_loaded_machine_is_no_mismatch():
    """Two commands in one period and none in the next, for LOADED_TICKS periods in the ABS phase: the rig
    holds its torque all along while the ABS pulsation moves the commands by more than the match tolerance
    but less than the hold tolerance: no fault.  (A hold the commands leave by more is a mismatch: the
    frozen-report test above.)"""
    p = Pair(TrialSpec(2, "emergency-dry", 0))
    abs_on = None
    while abs_on is None or p.k < abs_on + ABS_SETTLED_TICKS:
        assert p.k < TRIAL_TICKS and p.sim.fault is None, p.sim.fault_log
        if abs_on is None and p.sim.sim.world.s.b.abs_active:
            abs_on = p.k
        if p.k % CFG.display_every == 0:
            p.to_rig.append(p.sim.cue())
        p.tick()
    p.__class__ = LatePair  # from now on the machine is loaded
    start, held0 = p.k, p.rig.guard.held_ticks
    for _ in range(LOADED_TICKS):
        if p.k % CFG.display_every == 0:
            p.to_rig.append(p.sim.cue())
        p.tick()
    assert p.sim.fault_log == [], (p.sim.fault_log, p.sim.fatal_detail)
    assert p.rig.guard.held_ticks - held0 >= LOADED_TICKS // 2 - 1, "the rig read two commands every other period"
    assert len(set(p.applied[start + 1 :])) == 1, "the rig did not hold all along: the test tests nothing"
    cmds = _commands(p)[start:]
    moved = max(c.torque_nm for c in cmds) - min(c.torque_nm for c in cmds)
    assert moved > TOLERANCE_NM, f"the commands moved {moved:.2f} N*m only: the test tests nothing"
    print(f"held {p.applied[-1]:.2f} N*m for {LOADED_TICKS} ticks while the commands moved {moved:.2f} N*m")


# --------------------------------------------------------------------------- the sensors
BEFORE_BRAKING_S = 2.0  # s, trial time with the foot off the pedal at rest (the lead car brakes at 3-8 s)
FORCE_STEP_N = 50.0  # N, a force sensor's offset step: a quarter of a braking foot's force
STROKE_STEP_M = 0.02  # m, a stroke sensor's step: a fifth of the stroke, four max_stroke_rate steps
WATCHDOG_TICKS = int(round(CFG.controller.watchdog_s / DT))
PLANT = {c: i for i, c in enumerate(PLANT_COLUMNS)}


def _odd(row, cfg=CFG) -> bool:
    """A PedalState the rig made that contradicts itself, from the plant's log (the truth and what it
    reported): an end stop (the true stroke at either end) with a reported stroke mid-travel, or a
    reported force the pedal cannot have (negative, or at the rest stop above the motor's push)."""
    ctl, x_max = cfg.controller, cfg.pedal.max_stroke_m
    true_x, x, force = row[PLANT["pedal_stroke_m"]], row[PLANT["reported_stroke_m"]], row[PLANT["reported_force_n"]]
    stop = true_x <= 0.0 or true_x >= x_max
    push = max(row[PLANT["torque_applied_nm"]], 0.0) / ctl.lever_arm_m
    return (
        (stop and ctl.end_stop_margin_m < x < x_max - ctl.end_stop_margin_m)
        or force < -ctl.force_margin_n
        or (stop and x < x_max / 2 and force > push + ctl.force_margin_n)
    )


@pytest.mark.parametrize(
    "injection, reason",
    [
        (
            Injection("stroke-freeze", BEFORE_BRAKING_S),
            "implausible_force",
        ),  # frozen at rest: the foot pushes it to the floor
        (
            Injection("stroke-freeze", DURING_THE_REACH_S),
            "implausible_stroke",
        ),  # frozen mid-travel: it hits the floor stop
        (Injection("force-offset", BEFORE_BRAKING_S, force_n=FORCE_STEP_N), "implausible_force"),
        (Injection("force-offset", BEFORE_BRAKING_S, force_n=-FORCE_STEP_N), "implausible_force"),
    ],
    ids=lambda v: v.text() if isinstance(v, Injection) else v,
)
def test_a_sensor_that_no_longer_says_what_the_pedal_does_is_fatal(injection, reason):
    """A frozen stroke or a force sensor's offset shows as PedalStates that contradict themselves (judged
    here from the plant's log: the truth beside what it reported); after PEDAL_STATE_ODD_FRAMES of them in
    a row the simulator stops: of the commands from the first of that run on, at most
    PEDAL_STATE_ODD_FRAMES - 1 carry enable=1 (each frame is read before its tick's command)."""
    p = Pair(EMERGENCY, injections=(injection,))
    _run(p)
    assert p.sim.fatal == reason, (p.sim.fault_log, p.sim.fatal_detail)
    odd = [_odd(row) for row in p.rows]
    n = PEDAL_STATE_ODD_FRAMES
    first = next(k for k in range(len(odd)) if all(odd[k : k + n]))  # the first run of n (an impact is 1-2)
    assert first >= _onset_tick(p, injection.at_s), "contradictions before the fault: the control fails"
    cmds = _commands(p)
    enabled_after = [k for k in range(first, len(cmds)) if cmds[k].enable]
    assert len(enabled_after) <= PEDAL_STATE_ODD_FRAMES - 1, (first, enabled_after)
    print(
        f"{injection.text()}: {reason} {p.sim.fatal_detail}; first contradicting frame at tick {first}, "
        f"{len(enabled_after)} enable=1 commands from it"
    )


def test_a_stroke_sensor_step_is_an_implausible_stroke_at_once():
    p = Pair(EMERGENCY, injections=(Injection("stroke-jump", DURING_THE_REACH_S, stroke_m=STROKE_STEP_M),))
    _run(p)
    assert p.sim.fatal == "implausible_stroke"
    k0 = _onset_tick(p, DURING_THE_REACH_S)
    cmds = _commands(p)
    assert not any(c.enable for c in cmds[k0:]), "the command answering the jumped stroke is enable=0"


@pytest.mark.parametrize(
    "driver, seed, situation", [(9, 2, "emergency-dry"), (3, 1, "emergency-wet"), (15, 1, "emergency-wet")]
)
def test_the_hardest_impacts_at_the_rest_stop_are_no_implausible_force(driver, seed, situation):
    """The control of the force rule: the simulated drivers whose foot hits the pedal at rest hardest (the
    contact force runs up to 33 N ahead of the motor's push for a frame or two, more than the 20 N margin:
    measured over 240 simulated trials) raise no fault."""
    p = Pair(TrialSpec(4, situation, seed, driver))
    _run(p)
    assert p.sim.fault_log == [], p.sim.fault_log
    assert any(_impact(row) for row in p.rows), "no impact at the rest stop: the control tests nothing"
    print(f"driver {driver}: the force ran {max(map(_excess, p.rows)):.1f} N ahead of the push at the rest stop")


def _excess(row) -> float:
    """N, how far the pad force runs ahead of the motor's push at the rest stop (-inf away from it)."""
    if row[PLANT["pedal_stroke_m"]] > 0.0:
        return -np.inf
    return row[PLANT["reported_force_n"]] - max(row[PLANT["torque_applied_nm"]], 0.0) / CFG.controller.lever_arm_m


def _impact(row) -> bool:
    return _excess(row) > CFG.controller.force_margin_n


# --------------------------------------------------------------------------- the frames
def test_the_rigs_own_estop_zeroes_the_torque_at_once_and_the_command_follows():
    p = Pair(EMERGENCY, injections=(Injection("estop", DURING_THE_REACH_S),))
    _run(p, int(round(DURING_THE_REACH_S / DT)) + 50)
    k0 = _onset_tick(p, DURING_THE_REACH_S)
    assert p.applied[k0 - 1] > 40.0 and all(a == 0.0 for a in p.applied[k0:]), "cut in the onset tick"
    cmds = _commands(p)
    assert not any(c.enable for c in cmds[k0:]), "the onset tick's PedalState says estop: enable=0 from then"
    assert p.sim.fault_log == ["estop"]


@pytest.mark.parametrize("frames", [WATCHDOG_TICKS - 2, WATCHDOG_TICKS + 3])
def test_lost_pedal_states_past_the_watchdog_zero_the_torque_until_they_are_back(frames):
    p = Pair(EMERGENCY, injections=(Injection("pedal-drop", DURING_THE_REACH_S, frames=frames),))
    _run(p, int(round(DURING_THE_REACH_S / DT)) + 100)
    k0 = _onset_tick(p, DURING_THE_REACH_S)
    cmds = _commands(p)
    off = [k for k in range(k0, len(cmds)) if not cmds[k].enable]
    if frames <= WATCHDOG_TICKS:
        assert off == [] and p.sim.fault_log == [], p.sim.fault_log
        return
    # the last PedalState came in tick k0 - 1; its age passes the watchdog in the WATCHDOG_TICKS-th
    # tick after it (both are read at the tick's time: no detection tick in process)
    assert p.sim.fault_log == ["pedal_state_watchdog"]
    assert off[0] - (k0 - 1) <= WATCHDOG_TICKS + 1, (off[:3], k0)
    assert cmds[-1].enable, "torque is back once the PedalStates are"


def test_a_pedal_state_delay_past_the_watchdog_stops_the_torque_for_the_trial():
    """Every PedalState late by twice the watchdog: the gap at the onset is the watchdog; after it the
    late PedalStates say the motor is off while the MotorFeedbacks, on time, name our enable=1
    commands: rig_not_applying, kept to the trial's end."""
    delay_s = 2 * CFG.controller.watchdog_s
    p = Pair(EMERGENCY, injections=(Injection("pedal-delay", DURING_THE_REACH_S, duration_s=delay_s),))
    _run(p, int(round(DURING_THE_REACH_S / DT)) + 300)
    k0 = _onset_tick(p, DURING_THE_REACH_S)
    assert p.sim.fault_log == ["pedal_state_watchdog", "rig_not_applying"], p.sim.fault_log
    cmds = _commands(p)
    on = [k for k in range(k0, len(cmds)) if cmds[k].enable]
    assert on and max(on) - k0 <= WATCHDOG_TICKS + int(round(delay_s / DT)) + p.sim.not_applying_feedbacks, on
    assert not cmds[-1].enable


def test_a_pedal_state_delay_within_the_watchdog_is_not_seen():
    """The residual limit hw/README.md states: a transport delay shorter than the watchdog leaves no trace
    in the frames (counters run on, the stroke is plausible), so the loop renders with the longer delay."""
    p = Pair(EMERGENCY, injections=(Injection("pedal-delay", DURING_THE_REACH_S, frames=WATCHDOG_TICKS - 2),))
    _run(p)
    assert p.sim.fault_log == []


# --------------------------------------------------------------------------- the --inject syntax
def test_the_inject_option_reads_every_kind():
    got = parse_injections(
        "torque-stuck@9.05,pedal-drop=8@3,pedal-drop=12ms@4,pedal-delay=10ms@5,"
        "stroke-jump=20mm@6,force-offset=-50N@7,feedback-drop@8,estop@1.5"
    )
    assert got == (
        Injection("torque-stuck", 9.05),
        Injection("pedal-drop", 3.0, frames=8),
        Injection("pedal-drop", 4.0, duration_s=0.012),
        Injection("pedal-delay", 5.0, duration_s=0.01),
        Injection("stroke-jump", 6.0, stroke_m=0.02),
        Injection("force-offset", 7.0, force_n=-50.0),
        Injection("feedback-drop", 8.0),
        Injection("estop", 1.5),
    )
    assert [i.text() for i in got][:3] == ["torque-stuck@9.05", "pedal-drop=8@3", "pedal-drop=12ms@4"]


@pytest.mark.parametrize(
    "bad, why",
    [
        ("stuck@5", "unknown kind"),
        ("torque-stuck", "not KIND"),
        ("torque-stuck=3@5", "takes no value"),
        ("stroke-jump@5", "needs a value"),
        ("stroke-jump=20@5", "mm"),
        ("pedal-drop=2.5@5", "whole count"),
        ("pedal-drop=0@5", "positive"),
        ("estop@-1", "negative"),
        ("estop@soon", "seconds"),
        ("force-offset=nanN@5", "not a force"),
    ],
)
def test_a_bad_inject_option_is_one_line_naming_it(bad, why):
    with pytest.raises(UserError) as e:
        parse_injections(f"estop@1,{bad}")
    msg = str(e.value)
    assert "\n" not in msg and f"'{bad}'" in msg and why in msg, msg
