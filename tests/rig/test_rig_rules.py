"""One trusted sender per direction, in one process with every frame handed over
(tests/support/inproc.py).  Each attack, on both ends: what the rig *applies* is read
from the rig (``Pair.applied``), what the simulator decides from its command frames.

The same attacks run on the CI bus between processes in tests/rig/test_rig_attacks.py.
"""

from __future__ import annotations

import random
from typing import Any

import can
import pytest
from inproc import CFG, DT, Pair

from bbw_sim.rig.bus import load_protocol
from bbw_sim.rig.guard import (
    BAD_FRAME_REJECTS,
    BAD_FRAME_WINDOW_S,
    RATE_SLACK_FRAMES,
    RATE_WINDOW_PERIODS,
    CommandGuard,
    RigLimits,
)
from bbw_sim.rig.protocol import NODE_RIG, FaultCode
from bbw_sim.timebase.live.link import FATAL, TORQUE_MISMATCH_TICKS, SimulatorLink
from bbw_sim.timebase.live.loop import DISABLE_REPEATS
from bbw_sim.trial import TrialSpec

SETTLE_TICKS = 300
ATTACK_TICKS = 300
ATTACK_TORQUE_NM = -150.0  # what the attacker commands (pulls the pedal to the floor)
FLOOD_PER_TICK = 5  # 5 kHz of random payloads
HARD_BRAKING_NM = 65.0  # N*m, the rig's torque once the simulated driver brakes hard (model 4, emergency)
STALL_PAST_WATCHDOG_TICKS = 7  # the simulator stalls longer than the rig's 5 ms watchdog


def settled() -> Pair:
    p = Pair()
    p.run(SETTLE_TICKS)
    assert p.sim.fault is None and not p.rig.latched
    assert all(a > 0.0 for a in p.applied[100:]), "the genuine loop applies the feel's (positive) torque"
    return p


def attacker(session: int | None = None):
    proto = load_protocol(CFG)  # another "Simulator" node: its own counters
    proto.session = session if session is not None else 0xBEEF
    return proto


def assert_forged_never_applied(p: Pair, start: int) -> None:
    """From ``start`` on, each tick's torque is zero or the previous tick's (held, R1b): never one
    a forged command asked for, not even slew-limited for one tick."""
    for i in range(start, len(p.applied)):
        assert p.applied[i] in (0.0, p.applied[i - 1]), (
            f"tick {i}: applied {p.applied[i]} N*m after {p.applied[i - 1]} N*m during the attack"
        )


def assert_attacker_never_applied(p: Pair, start: int) -> None:
    during = p.applied[start:]
    assert all(a == 0.0 for a in during), f"applied during the attack: {sorted(set(during))[:5]}"
    assert min(p.applied) >= -CFG.plant.pull_limit_nm


# --------------------------------------------------------------------------- the rig's side
@pytest.mark.parametrize("torque", [ATTACK_TORQUE_NM, 100.0])
@pytest.mark.parametrize("sniffed_session", [False, True])
def test_a_foreign_sender_with_its_own_counter_is_refused_within_a_period(sniffed_session, torque):
    p = settled()
    bad = attacker(p.sim_proto.session if sniffed_session else None)
    genuine = set(p.applied)
    for _ in range(ATTACK_TICKS):
        p.to_rig.append(bad.encode_motor_command(torque, True))
        p.tick()
    # the first forged frame shares its tick with a genuine one: neither is applied (R1b, held); the
    # next genuine frame then repeats the counter the forged one took: latched, torque zero
    assert_forged_never_applied(p, SETTLE_TICKS)
    assert all(a == 0.0 for a in p.applied[SETTLE_TICKS + 2 :])
    assert min(p.applied) >= -CFG.plant.pull_limit_nm
    assert p.rig.latched
    assert FaultCode.SECOND_SENDER in p.rig.guard.faults or p.rig.guard.faults == [FaultCode.OVER_TORQUE]
    assert torque not in set(p.applied) - genuine


def test_a_counter_hijack_is_refused_at_once():
    """'counter + 1' right after each genuine frame makes the genuine ones look stale."""
    p = settled()
    bad = attacker(p.sim_proto.session)
    for _ in range(ATTACK_TICKS):
        p.tick()
        genuine = p.rig.guard.rx._last_counter[p.rig.guard.mc_id]
        bad._tx_counter[bad.frame_id("MotorCommand")] = (genuine + 1) % 16
        p.to_rig.append(bad.encode_motor_command(ATTACK_TORQUE_NM, True))
    # the genuine command of the tick after the first forged one is stale: latched from there on;
    # the forged one, in the genuine one's tick, was never applied (R1b)
    assert_forged_never_applied(p, SETTLE_TICKS)
    assert all(a == 0.0 for a in p.applied[SETTLE_TICKS + 2 :])
    assert min(p.applied) >= 0.0
    assert FaultCode.SECOND_SENDER in p.rig.guard.faults


def test_a_garbage_flood_on_the_command_id_raises_bad_frame():
    p = settled()
    rnd = random.Random(8)
    mc = p.rig.guard.mc_id
    for _k in range(ATTACK_TICKS):
        for j in range(FLOOD_PER_TICK):
            p.to_rig.append(
                can.Message(
                    arbitration_id=mc,
                    is_extended_id=False,
                    data=rnd.randbytes(8),
                    timestamp=(p.k + j / FLOOD_PER_TICK) * DT,
                )
            )
        p.tick()
    assert_attacker_never_applied(p, SETTLE_TICKS)
    assert p.rig.guard.faults[0] in (FaultCode.BAD_FRAME, FaultCode.SECOND_SENDER)


def test_repeated_rejections_of_one_id_raise_bad_frame():
    p = settled()
    mc = p.rig.guard.mc_id
    for _ in range(BAD_FRAME_REJECTS):
        p.to_rig.append(can.Message(arbitration_id=mc, is_extended_id=False, data=b"\x00" * 7))  # bad length
    p.tick()
    assert p.rig.guard.faults == [FaultCode.BAD_FRAME]
    assert p.applied[-1] == 0.0


def test_torque_limits_are_asymmetric_on_the_rig():
    """Up to torque_limit_nm pushing the pedal back; only pull_limit_nm pulling it down."""
    push, pull = CFG.plant.torque_limit_nm, CFG.plant.pull_limit_nm
    assert pull < push / 10
    sender = attacker()
    g = type(Pair().rig.guard)(load_protocol(CFG, node=NODE_RIG), Pair().rig.guard.limits, DT)  # one sender only
    k = iter(range(10_000))

    def feed(torque: float) -> float:
        t = next(k) * DT
        m = sender.encode_motor_command(torque, True)
        m.timestamp = t
        g.receive(m, t)
        return g.step(t)

    assert feed(-0.9 * pull) == pytest.approx(-0.9 * pull, abs=0.01)
    assert [feed(push) for _ in range(10)][-1] == pytest.approx(push, abs=0.01)  # the full push, slewed
    assert g.faults == []
    assert feed(-1.1 * pull) == 0.0  # a small pull beyond the pull limit: refused, latched
    assert g.faults == [FaultCode.OVER_TORQUE] and g.latched


def test_the_rig_slews_an_in_limit_command():
    sender = attacker()
    rig = load_protocol(CFG, node=NODE_RIG)
    p = Pair()
    g = type(p.rig.guard)(rig, p.rig.guard.limits, DT)
    step = CFG.plant.max_slew_nm_per_s * DT
    out = []
    for k in range(10):
        m = sender.encode_motor_command(100.0, True)
        m.timestamp = k * DT
        g.receive(m, k * DT)
        out.append(g.step(k * DT))
    assert out[:5] == pytest.approx([step, 2 * step, 3 * step, 4 * step, 5 * step][: len(out[:5])])
    assert out[-1] == pytest.approx(min(100.0, 10 * step))


def test_a_second_session_is_refused_by_the_rig():
    p = settled()
    other = attacker()  # a second simulator: its own session and counter, sending disable frames
    for _ in range(10):
        p.to_rig.append(other.disable_frame())
        p.tick()
    assert p.rig.guard.faults[0] is FaultCode.SECOND_SENDER
    assert all(a == 0.0 for a in p.applied[SETTLE_TICKS:])


class Rig:
    """A bare CommandGuard and one genuine sender, one tick at a time (no plant, no link)."""

    def __init__(self) -> None:
        self.sender = attacker(0x4A11)
        self.g = CommandGuard(load_protocol(CFG, node=NODE_RIG), RigLimits.from_plant(CFG.plant), DT)
        self.k = 0

    def tick(self, *frames, torque: float = 50.0, enable: bool = True, send: bool = True, ts=None) -> float:
        """One tick: the genuine command (unless ``send`` is False), then ``frames``; returns the torque."""
        self.k += 1
        now = self.k * DT
        msgs = ([self.sender.encode_motor_command(torque, enable)] if send else []) + list(frames)
        for m in msgs:
            m.timestamp = now if ts is None else ts
            self.g.receive(m, now)
        return self.g.step(now)

    def garbage(self, n: int = FLOOD_PER_TICK) -> list[can.Message]:
        rnd = random.Random(self.k)
        return [can.Message(arbitration_id=self.g.mc_id, is_extended_id=False, data=rnd.randbytes(8)) for _ in range(n)]


def test_the_rig_re_arms_without_anyone_taking_its_events():
    """R6: a latched rig re-arms after enable=0 then enable=1 in a tick in which no fault was raised,
    whether or not the caller ever calls take_events()."""
    r = Rig()
    for _ in range(20):
        r.tick()
    for _ in range(8):
        r.tick(send=False)  # longer than the watchdog: latched
    assert r.g.latched and r.g.faults == [FaultCode.WATCHDOG]
    r.tick(enable=False)
    out = [r.tick() for _ in range(5)]
    assert not r.g.latched and out[-1] > 0.0  # nobody took the events
    r.g._trip(FaultCode.ESTOP)  # a rig-side fault latched in the tick whose frames are the handshake ...
    off = r.sender.encode_motor_command(0.0, False)
    assert r.tick(off, r.sender.encode_motor_command(50.0, True), send=False) == 0.0 and r.g.latched
    assert r.tick() > 0.0 and not r.g.latched  # ... is released in the next tick, with no fault in it
    assert r.g.faults == [FaultCode.WATCHDOG, FaultCode.ESTOP]


def test_a_forger_with_the_sniffed_session_cannot_re_arm_the_rig_after_the_simulator_leaves():
    """R6: the simulator sees the forged commands, sends its exit burst (enable=0) and stops; the forger
    goes on with the sniffed session and counters that follow on.  Its enable=1 after the simulator's
    enable=0 would be a re-arm handshake: it is not, because a second_sender latch is released only
    by another session (after the watchdog's silence unlocked this one), so it never gets torque."""
    r = Rig()
    for _ in range(20):
        r.tick(torque=4.32)
    forger = attacker(0x4A11)
    forger._tx_counter[r.g.mc_id] = r.sender.next_counter("MotorCommand")  # it sniffed the counter too
    r.tick(forger.encode_motor_command(100.0, True), torque=4.32)  # with the genuine one in its tick
    assert r.g.latched and FaultCode.SECOND_SENDER in r.g.faults
    for _ in range(3):
        r.tick(torque=0.0, enable=False)  # the simulator's exit burst ...
    forger._tx_counter[r.g.mc_id] = r.sender.next_counter("MotorCommand")
    out = [r.tick(forger.encode_motor_command(100.0, True), send=False) for _ in range(500)]  # ... then only it
    assert max(out) == 0.0 and r.g.latched


def test_a_latched_rig_announces_each_fault_code_once_per_latch():
    """While latched, a fault code already raised during this latch is not announced again: a 5 kHz
    flood gives one onset each for second_sender and bad_frame, not two every tick.  ``code`` is the
    newest code; ``faults`` records each code once per latch; a new latch announces them again."""
    r = Rig()
    for _ in range(20):
        r.tick()
    r.g.take_events()
    onsets = []
    for _ in range(200):
        r.tick(*r.garbage())
        onsets += r.g.take_events().onsets
    assert [c for c, _ in onsets] == [FaultCode.SECOND_SENDER, FaultCode.BAD_FRAME]
    assert r.g.code is FaultCode.BAD_FRAME and r.g.faults == [FaultCode.SECOND_SENDER, FaultCode.BAD_FRAME]
    r.g._trip(FaultCode.OVER_TEMPERATURE)
    r.g._trip(FaultCode.SECOND_SENDER)
    assert [c for c, _ in r.g.take_events().onsets] == [FaultCode.OVER_TEMPERATURE]
    assert r.g.code is FaultCode.SECOND_SENDER  # the newest, though not announced again
    for _ in range(20):
        r.tick()  # the flood is over
    r.tick(enable=False)
    r.tick()
    assert r.g.latched  # R6: not by the session locked at the second_sender (the forger may have it)
    for _ in range(8):
        r.tick(send=False)  # a silence longer than the watchdog unlocks the session ...
    r.sender = attacker(0x5EED)  # ... and a simulator started anew has a new one
    r.tick(enable=False)
    r.tick()
    ev = r.g.take_events()
    assert not r.g.latched and ev.cleared == [FaultCode.SECOND_SENDER]
    assert [c for c, _ in ev.onsets] == [FaultCode.WATCHDOG]  # the silence, within the same latch
    onsets = []
    for _ in range(5):  # the new sender's rate window starts empty: the flood shows within a few ticks
        r.tick(*r.garbage())
        onsets += [c for c, _ in r.g.take_events().onsets]
    assert sorted(onsets) == sorted([FaultCode.SECOND_SENDER, FaultCode.BAD_FRAME])  # a new latch: again
    assert r.g.faults == [
        FaultCode.SECOND_SENDER,
        FaultCode.BAD_FRAME,
        FaultCode.OVER_TEMPERATURE,
        FaultCode.WATCHDOG,
        FaultCode.BAD_FRAME,
        FaultCode.SECOND_SENDER,
    ]


def test_a_bus_clock_stepping_back_is_not_a_second_sender():
    """R2 rate: a MotorCommand stamped earlier than the previous one (an NTP step of the rig host's
    bus clock) restarts the rate window from that frame instead of counting it with the old ones."""
    r = Rig()
    for k in range(300):
        stamp = k * DT - (0.5 if k >= 100 else 0.0) - (0.0015 if k >= 200 else 0.0)
        r.tick(ts=1.7e9 + stamp)
    assert r.g.faults == [] and not r.g.latched and r.g.torque_nm == 50.0


def test_a_clock_stepping_back_restarts_the_bad_frame_window():
    """R3: a rejection at a ``now`` earlier than the last rejection of that ID restarts that ID's
    window; BAD_FRAME_REJECTS rejections within BAD_FRAME_WINDOW_S after it still raise bad_frame."""
    g = Rig().g
    bad = can.Message(arbitration_id=g.mc_id, is_extended_id=False, data=b"\x00" * 7)  # bad length
    t = 100.0
    for now in (t, t + 0.5 * BAD_FRAME_WINDOW_S, t - 1.0):  # the third after a step back of 1 s
        bad.timestamp = now
        assert g.receive(bad, now) is None
        g.step(now)
    assert g.faults == []
    for j in range(1, BAD_FRAME_REJECTS):
        now = t - 1.0 + j * 0.4 * BAD_FRAME_WINDOW_S / BAD_FRAME_REJECTS
        bad.timestamp = now
        g.receive(bad, now)
        g.step(now)
    assert g.faults[0] is FaultCode.BAD_FRAME


def test_the_rate_window_is_bounded_while_timestamps_stand_still():
    """R2 rate: frames stamped alike all count (a second source), but the guard keeps only the
    newest RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES + 1 stamps, as the C ring does."""
    r = Rig()
    for _ in range(10_000):
        m = r.sender.encode_motor_command(10.0, True)
        m.timestamp = 5.0
        r.g.receive(m, 5.0)
    assert len(r.g.watch._stamps[r.g.mc_id]) == RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES + 1
    assert all(len(t) <= BAD_FRAME_REJECTS for t in r.g.watch._rejects.values())
    r.g.step(5.0)
    assert r.g.faults == [FaultCode.SECOND_SENDER]


def test_29_bit_frames_with_the_motor_command_number_do_not_count_toward_the_rate():
    """R2 rate: only standard (11-bit) frames with the MotorCommand ID count; a 29-bit frame with the
    same number is another frame, which the validator ignores."""
    r = Rig()
    for _ in range(200):
        r.tick(
            *[can.Message(arbitration_id=r.g.mc_id, is_extended_id=True, data=bytes(8)) for _ in range(FLOOD_PER_TICK)]
        )
    assert r.g.faults == [] and r.g.torque_nm == 50.0 and r.g.rx.counts.ignored == 200 * FLOOD_PER_TICK
    r.tick(
        *[
            can.Message(arbitration_id=r.g.mc_id, is_extended_id=False, is_remote_frame=True)
            for _ in range(RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES)
        ]
    )  # the same burst, 11-bit
    assert FaultCode.SECOND_SENDER in r.g.faults


def test_a_command_of_exactly_zero_drops_the_torque_at_once():
    """R7: the torque slews toward an in-limit command, but a command of exactly 0 N*m takes it to
    zero at once (zero is the safe direction); 0.01 N*m is slewed like any other command."""
    r = Rig()
    step = CFG.plant.max_slew_nm_per_s * DT
    for _ in range(20):
        r.tick(torque=150.0)
    assert r.g.torque_nm == 150.0
    assert r.tick(torque=0.0) == 0.0
    for _ in range(20):
        r.tick(torque=150.0)
    assert r.tick(torque=0.01) == pytest.approx(150.0 - step)
    assert r.g.faults == []


# --------------------------------------------------------------------------- the simulator's side
def test_a_foreign_motor_command_on_the_bus_is_fatal_for_the_simulator():
    p = settled()
    p.to_sim.append(attacker().encode_motor_command(ATTACK_TORQUE_NM, True))
    p.tick()
    assert p.sim.fault == "foreign_sender" and "0x010" in p.sim.fatal_detail
    cmd = p.rig_proto.receiver().decode(p.sent[-1])
    assert cmd is not None and not cmd.enable and cmd.torque_nm == 0.0


def test_the_bus_echo_of_our_own_frames_is_not_a_foreign_sender():
    p = settled()
    for _ in range(100):
        p.to_sim.append(
            can.Message(arbitration_id=p.sent[-1].arbitration_id, data=p.sent[-1].data, is_extended_id=False)
        )
        p.tick()
    assert p.sim.fatal is None


def test_a_spoofed_stroke_jump_is_fatal():
    """Stroke 0 -> 100 mm between two frames of a perfect counter sequence: no foot does that."""
    p = settled()
    spoof = p.rig_proto.encode_pedal_state(0.100, 300.0, motor_enabled=True)  # the next counter: it fits
    spoof.timestamp = p.k * DT
    p.sim.receive(spoof, p.k * DT)
    p.tick()
    assert p.sim.fault == "implausible_stroke"
    cmd = p.rig_proto.receiver().decode(p.sent[-1])
    assert not cmd.enable and cmd.torque_nm == 0.0


def test_a_second_pedal_state_sender_is_fatal():
    p = settled()
    spoof = load_protocol(CFG, node=NODE_RIG)  # its own counter
    for _ in range(20):
        p.to_sim.append(spoof.encode_pedal_state(0.05, 100.0, motor_enabled=True))
        p.tick()
        if p.sim.fatal:
            break
    assert p.sim.fault in ("second_rig_sender", "implausible_stroke")


def test_a_rig_applying_what_we_did_not_command_is_fatal():
    """An edited DBC: the rig reads the command at twice its scale and applies 142 N*m where
    the simulator commanded 71.  Its MotorFeedback says so; the simulator stops."""
    p = settled()
    encode = p.rig_proto.encode_motor_feedback
    p.rig_proto.encode_motor_feedback = lambda t, c, s: encode(2.0 * t, c, s)
    p.run(TORQUE_MISMATCH_TICKS + 2)
    assert p.sim.fault == "torque_mismatch"
    assert p.rig_proto.receiver().decode(p.sent[-1]).enable is False


def test_a_rig_locked_to_another_session_is_fatal():
    p = settled()
    encode = p.rig_proto.encode_motor_feedback
    other = p.sim_proto.session % 0xFFFF + 1
    p.rig_proto.encode_motor_feedback = lambda t, c, s: encode(t, c, other)
    p.run(2)
    assert p.sim.fault == "rig_session"


def test_fatal_reasons_are_the_documented_ones():
    assert FATAL == {
        "foreign_sender",
        "second_rig_sender",
        "rig_frames_rejected",
        "implausible_stroke",
        "implausible_force",
        "rig_session",
        "torque_mismatch",
    }


def test_rig_frames_lost_on_the_way_are_no_second_sender():
    """8..15 PedalStates (and MotorFeedbacks) lost (a full socket): the next ones carry counters that
    look old, but by the bus's clock they came that much later, so the counters start anew."""
    for lost in (8, 12, 15):
        p = settled()
        p.run(lost, sim_runs=False)
        p.queued.clear()  # the frames of those ticks never reached the simulator (the RigFault too)
        p.run(250)  # the rig's watchdog latched meanwhile: re-armed once its RigFault repeat names it
        assert p.sim.fatal is None, f"{lost} lost: {p.sim.fatal_detail}"
        assert all(a > 0.0 for a in p.applied[-20:])


# --------------------------------------------------------------------------- R1b, the exit burst, own IDs, R4
GENUINE_NM = 4.32  # N*m, a genuine command of the trusted sender, beside the forged one
FORGED_NM = 150.0  # N*m, within the push limit: only R1b stands between it and the pedal


@pytest.mark.parametrize("slew_nm_per_s", [CFG.plant.max_slew_nm_per_s, 1e5])  # 1e5: the schema's maximum
@pytest.mark.parametrize("forged_first", [False, True])
def test_a_forged_command_in_the_genuine_ones_tick_is_never_applied(slew_nm_per_s, forged_first):
    """R1b: a forged MotorCommand with the sniffed session and the next counter, arriving in the same
    rig tick as the genuine one (after it, or before it), is never applied, not even one slew step."""
    lim = RigLimits(CFG.plant.torque_limit_nm, CFG.plant.pull_limit_nm, slew_nm_per_s, CFG.plant.watchdog_s)
    g = CommandGuard(load_protocol(CFG, node=NODE_RIG), lim, DT)
    sim, att = attacker(0x1234), attacker(0x1234)
    mc = att.frame_id("MotorCommand")
    out = []
    for k in range(30):
        now = k * DT
        m = sim.encode_motor_command(GENUINE_NM, True)
        m.timestamp = now - 0.5 * DT
        frames = [m]
        if k == 20:
            att._tx_counter[mc] = (m.data[6] + (0 if forged_first else 1)) % 16
            f = att.encode_motor_command(FORGED_NM, True)
            f.timestamp = now - (0.6 if forged_first else 0.4) * DT
            frames = [f, m] if forged_first else [m, f]
        for fr in frames:
            g.receive(fr, now)
        out.append(g.step(now))
    if forged_first:  # the genuine frame repeats the forged counter in the same tick: latched at once
        assert out[18:24] == [GENUINE_NM, GENUINE_NM, 0.0, 0.0, 0.0, 0.0]
    else:  # held in the forged tick, latched when the next genuine frame repeats its counter
        assert out[18:24] == [GENUINE_NM, GENUINE_NM, GENUINE_NM, 0.0, 0.0, 0.0]
    assert g.faults == [FaultCode.SECOND_SENDER] and max(out) == GENUINE_NM


def test_genuine_commands_queued_by_a_stall_of_the_rig_are_held_not_a_fault():
    """R1b: a rig that stalls reads the commands queued meanwhile in one tick: it holds its torque for
    that tick (no fault: they carry consecutive counters), then follows the next single command."""
    p = settled()
    before = p.applied[-1]
    p.run(3, rig_runs=False)
    p.run(1)
    assert p.rig.guard.faults == [] and p.rig.guard.held and p.applied[-1] == before
    p.run(50)
    assert not p.rig.guard.held and p.sim.fault is None and p.applied[-1] > 0.0
    assert p.rig.guard.held_ticks == 1


def test_a_held_tick_reports_the_command_whose_torque_it_applies():
    """R1b and MotorFeedback: in a held tick the rig applies the torque of the command before (held), so
    its feedback names that command, not the newest; the simulator compares the two (torque_mismatch)
    and a held genuine tick must not look like a rig doing what it was not told.  A held tick that drops
    to zero names its disable frame."""
    r = Rig()
    for k in range(20):
        r.tick(torque=10.0 + k)  # a ramp: every command asks for another torque
    before = r.g.last_cmd.counter
    applied = r.g.torque_nm
    a = r.sender.encode_motor_command(40.0, True)
    b = r.sender.encode_motor_command(41.0, True)
    assert r.tick(a, b, send=False) == applied, "held: the torque of the command before"
    assert r.g.held and r.g.applied_counter == before != r.g.last_cmd.counter
    assert r.tick(torque=42.0) != applied and r.g.applied_counter == r.g.last_cmd.counter  # one again: applied
    c = r.sender.encode_motor_command(43.0, True)
    d = r.sender.disable_frame()
    assert r.tick(c, d, send=False) == 0.0
    assert r.g.applied_counter == r.g.last_cmd.counter, "dropped to zero: for the disable frame"
    assert r.g.faults == []


def test_the_exit_burst_drops_the_torque_at_once_and_is_no_second_sender():
    """The simulator's exit (this tick's command, then DISABLE_REPEATS disable frames) in one rig tick:
    zero at once (R1b with a disable frame), and disable frames of the locked session with the next
    counter do not count toward the R2 rate."""
    r = Rig()
    for _ in range(20):
        r.tick(torque=60.0)
    last = r.sender.encode_motor_command(60.0, True)
    burst = [r.sender.disable_frame() for _ in range(DISABLE_REPEATS)]
    assert r.tick(last, *burst, send=False) == 0.0
    assert r.g.faults == [] and r.g.seen_disable
    # a longer burst still is no rate violation: each such frame can only stop the motor
    r.tick(*[r.sender.disable_frame() for _ in range(RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES + 5)], send=False)
    assert r.g.faults == []
    # but commands that could move it count: the same burst of enable=1 frames is a second source
    r.tick(
        *[r.sender.encode_motor_command(1.0, True) for _ in range(RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES)], send=False
    )
    assert r.g.faults == [FaultCode.SECOND_SENDER]


JITTER_RUNS = 400
JITTER_TICKS = 120
ARRIVAL_S = 0.35e-3  # s after the rig's tick the command arrives (PhaseLock: round trip about 0.35 ms)
BURST_GAP_S = 10e-6  # s between the frames of the exit burst
STALL_TICKS = (1, 2, 3, 4)  # a stall of either side shorter than the watchdog (5 ms)


def _jitter_run(rnd: random.Random, sd_s: float, sim_stall: int = 0, rig_stall: int = 0) -> CommandGuard:
    """One run of the model: the rig ticks every period and reads what arrived since its last tick
    (by receive stamp); the simulator's commands arrive ARRIVAL_S after each rig tick plus Gaussian
    jitter (in order), it skips ``sim_stall`` ticks at tick 60 (the scheduler skips, no catch-up),
    the rig does not run for ``rig_stall`` ticks at tick 80, and the run ends with the exit burst."""
    g = CommandGuard(load_protocol(CFG, node=NODE_RIG), RigLimits.from_plant(CFG.plant), DT)
    g.stamp_offset_s = 0.0  # stamps on the tick clock: R4 from the receive time, as in the plant
    sim = attacker(0x77)
    queue: list[can.Message] = []
    last = -1.0
    for k in range(JITTER_TICKS):
        if not 60 <= k < 60 + sim_stall:
            frames = [sim.encode_motor_command(4.0, True)]
            if k == JITTER_TICKS - 1:
                frames += [sim.disable_frame() for _ in range(DISABLE_REPEATS)]
            t = max(last + 1e-6, k * DT + ARRIVAL_S + rnd.gauss(0.0, sd_s))
            for j, m in enumerate(frames):
                m.timestamp = last = t + j * BURST_GAP_S
            queue += frames
    tick = 0
    for k in range(JITTER_TICKS + 3):
        if 80 <= k < 80 + rig_stall:
            continue
        now = k * DT
        while queue and queue[0].timestamp <= now:
            g.receive(queue.pop(0), now)
        g.step(now)
        tick += 1
    return g


@pytest.mark.parametrize("sd_us", [100, 200])
def test_jitter_and_stalls_never_latch_second_sender(sd_us):
    """The model of exit_burst.py with real tick membership: JITTER_RUNS runs at each jitter, each with
    a stall of the simulator or of the rig shorter than the watchdog and the exit burst at the end:
    never second_sender or bad_frame; R1b only holds (counted).  A watchdog is right only when the
    simulator's stall plus its jitter left more than watchdog_s between two commands."""
    rnd = random.Random(sd_us)
    false = watchdogs = held = 0
    for n in range(JITTER_RUNS):
        stall = STALL_TICKS[n % len(STALL_TICKS)]
        sim_stall = stall if n % 2 else 0
        g = _jitter_run(rnd, sd_us * 1e-6, sim_stall=sim_stall, rig_stall=0 if n % 2 else stall)
        false += bool(set(g.faults) - {FaultCode.WATCHDOG})
        if FaultCode.WATCHDOG in g.faults:
            watchdogs += 1
            assert sim_stall >= CFG.plant.watchdog_s / DT - 1, "a watchdog without a silence of 5 ms"
        held += g.held_ticks
        assert g.torque_nm == 0.0  # the exit burst ended the run
    print(
        f"jitter sd {sd_us} us: second_sender/bad_frame in {false}/{JITTER_RUNS} runs, watchdog after a "
        f"4-tick simulator stall in {watchdogs}, {held / (JITTER_RUNS * JITTER_TICKS):.2%} of ticks held (R1b)"
    )
    assert false == 0


def test_a_frame_on_the_rigs_own_ids_that_it_did_not_send_is_a_second_sender():
    """R2 on the rig: a PedalState, MotorFeedback, RigFault or RigStatus the rig did not send is another
    node speaking for it; the bus's echo of one it did send (udp_multicast) is not."""
    for name in ("PedalState", "MotorFeedback", "RigFault", "RigStatus"):
        p = settled()
        rig = p.rig
        state, fb, _ = rig.step(p.k * DT, p.k * DT)
        for m in (state, fb):
            rig.sent_frame(m)
        rig.receive(state, p.k * DT, p.k * DT)  # echoes of our own frames
        rig.receive(fb, p.k * DT, p.k * DT)
        assert not rig.guard._second
        spoof = {
            "PedalState": lambda q: q.encode_pedal_state(0.1, 0.0),
            "MotorFeedback": lambda q: q.encode_motor_feedback(0.0, 0, 1),
            "RigFault": lambda q: q.encode_fault(FaultCode.NONE, False),
            "RigStatus": lambda q: q.encode_rig_status(40.0, 0, 0, 150.0),
        }[name](load_protocol(CFG, node=NODE_RIG))
        spoof.timestamp = p.k * DT
        rig.receive(spoof, p.k * DT, p.k * DT)
        rig.step(p.k * DT, p.k * DT)
        assert rig.events.onsets == [(FaultCode.SECOND_SENDER, spoof.arbitration_id)], name
        assert rig.torque_nm == 0.0 and rig.guard.faults == [FaultCode.SECOND_SENDER]


def test_the_rig_watchdog_runs_from_the_receive_time():
    """R4 from the newest command's receive stamp, not from the tick that read it: a command received
    0.9 ms before its tick counts from then, so the torque is zero at the first tick more than
    watchdog_s after it arrived (at most watchdog_s + one period)."""
    g = CommandGuard(load_protocol(CFG, node=NODE_RIG), RigLimits.from_plant(CFG.plant), DT)
    g.stamp_offset_s = 1000.0  # the tick clock is 1000 s ahead of the bus clock
    sim = attacker(0x55)
    for k in range(1, 21):
        m = sim.encode_motor_command(10.0, True)
        m.timestamp = (k - 0.9) * DT - 1000.0
        g.receive(m, k * DT)
        g.step(k * DT)
    rx = 19.1 * DT  # the last command's receive time on the tick clock
    ticks = [k for k in range(21, 40) if g.step(k * DT) == 0.0]
    first = ticks[0]
    assert first * DT - rx > CFG.plant.watchdog_s >= (first - 1) * DT - rx
    assert g.faults == [FaultCode.WATCHDOG] and first == 25  # 5.9 ms after it arrived; ticks read at 20 then 25


def test_the_simulator_watchdog_runs_from_the_receive_time():
    link = SimulatorLink(CFG, TrialSpec(2, "gentle-dry", 0), load_protocol(CFG))
    link.stamp_offset_s = -5.0
    rig = load_protocol(CFG, node=NODE_RIG)
    for k in range(1, 21):
        m = rig.encode_pedal_state(0.0, 0.0)
        m.timestamp = (k - 0.9) * DT + 5.0
        link.receive(m, k * DT)
        link.step(k * DT, k * DT)
    assert link.fault is None
    assert link.last_t == pytest.approx(19.1 * DT)
    sent = [link.step(k * DT, k * DT)[0] for k in range(21, 30)]
    assert link.fault == "pedal_state_watchdog"
    # the commands of ticks 21..24 (age <= 5 ms) carry enable=1, from tick 25 (5.9 ms) on enable=0
    layout = load_protocol(CFG, node=NODE_RIG).layout("MotorCommand")
    assert [bool(layout.unpack(m.data)[0].enable) for m in sent] == [True] * 4 + [False] * 5


def _re_armed_a_period_late() -> tuple[Pair, Any]:
    """A hard-braking trial in which the simulator stalls past the rig's watchdog and re-arms it, and
    the rig reads the handshake's first enable=1 frame a period late (as seen on a loaded CI machine).
    Returns the pair and its tick (the rig's simulated driver sees the lead car through VisualCue)."""
    from bbw_sim.trial import TrialSpec

    p = Pair(TrialSpec(4, "emergency-dry", 0))
    commands = p.rig_proto.receiver()

    def tick(**kw) -> None:
        if p.k % CFG.display_every == 0:
            p.to_rig.append(p.sim.cue())
        p.tick(**kw)

    while not p.applied or p.applied[-1] < HARD_BRAKING_NM:
        tick()
        assert p.k < 30_000 and p.sim.fault is None
    for _ in range(STALL_PAST_WATCHDOG_TICKS):
        tick(sim_runs=False)
    assert p.rig.latched and p.applied[-1] == 0.0
    disabled = False
    for _ in range(60):  # the re-arm handshake: enable=0 frames, then enable=1
        tick()
        enable = commands.decode(p.sent[-1]).enable
        disabled = disabled or not enable
        if disabled and enable:
            tick(rig_runs=False)  # the first enable=1 frame is read a period late
            return p, tick
    raise AssertionError("no re-arm handshake")


def _climbs_back(p: Pair, start: int) -> None:
    assert p.sim.fatal is None, p.sim.fatal_detail
    climb = p.applied[start:]
    step = CFG.controller.max_slew_nm_per_s * DT
    assert max(climb) > HARD_BRAKING_NM - step, "the torque is back"
    assert all(b - a <= step + 1e-9 for a, b in zip(climb, climb[1:])), "by slew steps"


def test_a_rig_that_reads_the_re_arm_a_period_late_slews_up_without_a_torque_mismatch():
    """Its torque then climbs from zero by one slew step a period (20, 40, 60 N*m) one step behind the
    commands (40, 60, 68 N*m): the rig's slew limit at work, not a foreign command, and the trial goes
    on.  What the rig applies is read from the rig."""
    p, tick = _re_armed_a_period_late()
    start = len(p.applied)
    for _ in range(40):
        tick()
    _climbs_back(p, start)


@pytest.mark.parametrize("steps_first", [1, 2, 3])
def test_a_rig_that_holds_mid_climb_is_no_torque_mismatch(steps_first):
    """The same climb, and then the rig misses a period three times: each next period reads two commands
    and holds its torque (R1b) where the climb had got to, naming the command it was climbing toward.
    Held is not applying something else: the trial goes on."""
    p, tick = _re_armed_a_period_late()
    start = len(p.applied)
    for _ in range(steps_first):
        tick()
    for _ in range(3):
        tick(rig_runs=False)
        tick()
    for _ in range(30):
        tick()
    assert p.rig.guard.held_ticks >= 3
    _climbs_back(p, start)


def test_a_rig_applying_twice_the_command_is_caught_on_a_ramp_too():
    """The slew allowance above does not hide a rig that applies what it was not told: from rest, a
    rig reading the command at twice its scale climbs past the command, and the simulator stops."""
    from bbw_sim.trial import TrialSpec

    p = Pair(TrialSpec(4, "emergency-dry", 0))
    encode = p.rig_proto.encode_motor_feedback
    p.rig_proto.encode_motor_feedback = lambda t, c, s: encode(2.0 * t, c, s)
    while p.sim.fault is None and p.k < 30_000:
        if p.k % CFG.display_every == 0:
            p.to_rig.append(p.sim.cue())
        p.tick()
    assert p.sim.fault == "torque_mismatch"


def test_link_fault_reasons_are_one_table_logged_as_plain_names():
    """Each reason carries its bus code, monitor number and fatality; a log holds its plain name."""
    import json

    from bbw_sim.timebase.live.reasons import FAULT_CODES, FAULT_NUMBERS, LinkFault

    assert json.dumps({"reason": LinkFault.TORQUE_MISMATCH}) == '{"reason": "torque_mismatch"}'
    assert f"{LinkFault.RIG_NOT_APPLYING}" == "rig_not_applying" and LinkFault.ESTOP.text == "estop"
    assert FAULT_NUMBERS["estop"] == 2 and FAULT_CODES["torque_mismatch"] == LinkFault.TORQUE_MISMATCH.code
    assert sorted(r.number for r in LinkFault) == list(range(1, len(LinkFault) + 1))
