"""The simulator and the rig in one process, every frame handed over (tests/support/inproc.py): re-arming.

A stall on the simulator's side longer than the rig's 5 ms watchdog latches the
rig (hw/README.md rig rule R4).  The simulator re-arms such a rig itself with the
enable 0 -> 1 handshake (simulator rule 6); a rig latched for any other reason
(over-temperature, over-torque, a second sender) gets torque back only when the
operator says so.  What the rig applies is read from the rig (``Pair.applied``),
not from the simulator's own decision.
"""

from inproc import Pair

from bbw_sim.rig.protocol import FaultCode

STALL_TICKS = 8  # the simulator sends nothing for 8 ms: longer than the rig's 5 ms watchdog
SETTLE_TICKS = 200
WAIT_TICKS = 500  # 0.5 s: far longer than any automatic re-arm takes


def test_a_rig_latched_during_a_simulator_stall_is_re_armed():
    p = Pair()
    p.run(SETTLE_TICKS)
    assert all(a != 0.0 for a in p.applied[50:])
    p.run(STALL_TICKS, sim_runs=False)
    assert p.rig.guard.faults == [FaultCode.WATCHDOG]
    p.run(50)
    after = p.applied[SETTLE_TICKS + STALL_TICKS :]
    assert after[0] == 0.0  # latched: no torque even though commands flow again
    resumed = next(i for i, a in enumerate(after) if a != 0.0)
    assert resumed <= 5  # a few ms, not the rest of the trial
    assert all(a != 0.0 for a in after[resumed:])
    assert p.sim.rearms == 1


def _latch(p: Pair, code: FaultCode) -> None:
    """The rig's firmware latches ``code`` on its own (e.g. its temperature sensor)."""
    p.rig.guard._trip(code)


def test_a_rig_latched_for_another_reason_waits_for_the_operator():
    p = Pair()
    p.run(SETTLE_TICKS)
    _latch(p, FaultCode.OVER_TEMPERATURE)
    p.run(WAIT_TICKS)
    # the cause may have cleared long ago: without the operator the rig stays off
    assert all(a == 0.0 for a in p.applied[SETTLE_TICKS:])
    assert p.sim.rearms == 0
    assert p.sim.waiting_for_operator
    assert p.rig.latched
    p.sim.operator_rearm()
    p.run(50)
    tail = p.applied[SETTLE_TICKS + WAIT_TICKS :]
    resumed = next(i for i, a in enumerate(tail) if a != 0.0)
    assert resumed <= 5
    assert not p.rig.latched and p.sim.rearms == 1


def test_no_re_arm_without_a_latch():
    p = Pair()
    p.run(1000)
    assert p.sim.rearms == 0
    assert p.rig.guard.faults == []
    assert all(a != 0.0 for a in p.applied[50:])


def test_a_stall_on_top_of_another_latch_does_not_make_it_re_armable():
    """Over-temperature latched, then the simulator stalls and the rig's watchdog fires too: the
    rig still reports over-temperature, and the simulator still waits for the operator."""
    p = Pair()
    p.run(SETTLE_TICKS)
    _latch(p, FaultCode.OVER_TEMPERATURE)
    p.run(20)
    p.run(STALL_TICKS, sim_runs=False)
    assert FaultCode.WATCHDOG in p.rig.guard.faults
    assert p.rig.guard.code is FaultCode.OVER_TEMPERATURE
    p.run(WAIT_TICKS)
    assert all(a == 0.0 for a in p.applied[SETTLE_TICKS:])
    assert p.sim.rearms == 0 and p.sim.waiting_for_operator and p.rig.latched


LATE_TICKS = 7  # the rig's frames reach the simulator 7 ms late: a busy machine, beyond any re-arm wait
RIG_STALL_TICKS = 7  # the rig (its process) does not run for 7 ms: the simulator's PedalState watchdog fires


def test_a_slow_round_trip_after_a_rig_stall_is_not_taken_for_a_rig_that_does_not_apply():
    """The rig stalls, the simulator's watchdog sends enable=0, then torque comes back, while the
    rig's frames take 7 ms to reach the simulator (a loaded machine).  Until the rig's own frames
    name an enable=1 command, its "drive off" is not a rig that ignores us (else a trial on a
    loaded machine is aborted as rig_not_applying)."""
    p = Pair(latency_ticks=LATE_TICKS)
    p.run(SETTLE_TICKS)
    p.run(RIG_STALL_TICKS, rig_runs=False)
    assert "pedal_state_watchdog" in p.sim.fault_log
    p.run(WAIT_TICKS)
    assert "rig_not_applying" not in p.sim.fault_log, p.sim.fault_log
    tail = p.applied[SETTLE_TICKS:]
    off = tail.index(0.0)  # the simulator's enable=0 reached the rig
    resumed = next(i for i, a in enumerate(tail) if i > off and a != 0.0)
    assert resumed - off <= 3 * LATE_TICKS and all(a != 0.0 for a in tail[resumed:])


def test_a_rig_whose_drive_stays_off_without_a_fault_is_noticed():
    """A rig that reports no fault yet never applies (its drive's enable line is cut): the
    simulator stops asking for torque and names it, instead of rendering nothing all trial."""
    p = Pair()
    p.run(SETTLE_TICKS)

    class DeadDrive(type(p.rig.guard)):
        applying = property(lambda self: False)

        def step(self, now):
            super().step(now)
            self.torque_nm = 0.0
            return 0.0

    p.rig.guard.__class__ = DeadDrive
    p.run(50)
    assert p.sim.fault == "rig_not_applying"
    enabled = [m.data[2] & 1 for m in p.sent[SETTLE_TICKS:]]
    first_off = enabled.index(0)
    assert first_off <= 10 and not any(enabled[first_off:])  # enable=0 from then on, for good
