"""The simulator and the rig in one process, frames handed over directly: re-arming a latched rig.

A stall on the simulator's side longer than the rig's 5 ms watchdog latches the
rig (hw/README.md rig rule 4).  If the simulator never saw the rig's fault bit,
it must notice ``motor_enabled`` = 0 and do the enable 0 -> 1 handshake
(simulator rule 6); otherwise the pedal would stay limp for the rest of the trial.
"""

from bbw_sim.rig.bus import load_protocol
from bbw_sim.rig.protocol import NODE_RIG
from bbw_sim.run.live.link import REARM_DISABLE_FRAMES, SimulatorLink
from bbw_sim.rig.plant import VirtualRig
from bbw_sim.trial import TrialSpec, load_config

CFG = load_config(rig="ci")
STALL_TICKS = 8  # the simulator sends nothing for 8 ms: longer than the rig's 5 ms watchdog


def run(ticks: int, stall_at: int):
    spec = TrialSpec(2, "gentle-dry", 0)
    sim = SimulatorLink(CFG, spec, load_protocol(CFG))
    rig = VirtualRig(CFG, spec, load_protocol(CFG, node=NODE_RIG))
    dt = CFG.dt
    applied = []
    state = None
    for k in range(ticks):
        now = k * dt
        state, _ = rig.step(now, now)
        rig.sent(rig.pending_counter, now)
        stalled = stall_at <= k < stall_at + STALL_TICKS
        if not stalled:
            # the simulator, back from a stall, reads only the newest state: the rig's fault bit,
            # set while commands were missing, may already be clear again by then
            sim.receive(state, now)
            cmd, _ = sim.step(k * dt, now)
            cmd.timestamp = now
            rig.receive(cmd, now, now)
        applied.append(rig.torque_nm)
    return sim, rig, applied


def test_a_rig_latched_during_a_simulator_stall_is_re_armed():
    """The rig reports its watchdog in PedalState.fault; the simulator answers with enable=0 and re-arms."""
    stall_at = 200
    sim, rig, applied = run(400, stall_at)
    assert rig.faults == 1  # the rig's watchdog fired during the stall and latched
    assert all(a != 0.0 for a in applied[50:stall_at])
    after = applied[stall_at + STALL_TICKS:]
    assert after[0] == 0.0  # latched: no torque even though commands flow again
    resumed = next(i for i, a in enumerate(after) if a != 0.0)
    assert resumed <= 4  # a few ms, not the rest of the trial
    assert all(a != 0.0 for a in after[resumed:])


def test_a_latch_the_simulator_never_saw_is_re_armed_from_motor_enabled():
    """A rig latched without a fault frame reaching the simulator (hw/README.md simulator rule 6):
    PedalState keeps saying motor_enabled=0 while enable=1 is commanded, so the simulator re-arms."""
    spec = TrialSpec(2, "gentle-dry", 0)
    sim = SimulatorLink(CFG, spec, load_protocol(CFG))
    rig = VirtualRig(CFG, spec, load_protocol(CFG, node=NODE_RIG))
    dt = CFG.dt
    applied = []
    latch_at = 200
    for k in range(400):
        now = k * dt
        if k == latch_at:
            rig.latched, rig.seen_disable = True, False  # e.g. a glitch on the rig's side
        state, _ = rig.step(now, now)
        rig.sent(rig.pending_counter, now)
        sim.receive(state, now)
        cmd, _ = sim.step(k * dt, now)
        cmd.timestamp = now
        rig.receive(cmd, now, now)
        applied.append(rig.torque_nm)
    after = applied[latch_at:]
    resumed = next(i for i, a in enumerate(after) if a != 0.0)
    assert resumed <= sim.rearm_wait_ticks + REARM_DISABLE_FRAMES + 3
    assert all(a != 0.0 for a in after[resumed:])
    assert sim.rearms == 1 and "rearm" in [name for name, _ in sim.events]


def test_no_re_arm_without_a_latch():
    sim, rig, applied = run(400, stall_at=10_000)
    assert rig.faults == 0 and sim.rearms == 0
    assert all(a != 0.0 for a in applied[50:])
