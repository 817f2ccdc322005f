"""Fuzzed frames into both ends of the loop never produce a torque outside the limits,
which are asymmetric: up to the limit pushing the pedal back, a little pulling it down."""

import math

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bbw_sim.config import load_config
from bbw_sim.rig.bus import load_protocol
from bbw_sim.rig.plant import VirtualRig
from bbw_sim.rig.protocol import NODE_RIG
from bbw_sim.timebase.live import SimulatorLink
from bbw_sim.trial import TrialSpec

CFG = load_config(rig="ci")
SIM = load_protocol(CFG)
RIG = load_protocol(CFG, node=NODE_RIG)
PS_ID = SIM.frame_id("PedalState")
MC_ID = SIM.frame_id("MotorCommand")
LIMIT = CFG.controller.max_torque_nm  # N*m, pushing the pedal back toward rest
PULL = CFG.controller.max_pull_torque_nm  # N*m, the most it may pull the pedal toward the floor


def raw(fid):
    return st.builds(
        lambda d: can.Message(arbitration_id=fid, data=d, is_extended_id=False), st.binary(min_size=0, max_size=8)
    )


valid_state = st.builds(
    lambda x, f, e: RIG.encode_pedal_state(x, f, estop_pressed=e),
    st.floats(-0.005, 0.12),
    st.one_of(st.none(), st.floats(-2000, 2000)),
    st.booleans(),
)
valid_cmd = st.builds(lambda tq, en: SIM.encode_motor_command(tq, en), st.floats(-200, 200), st.booleans())
replayed = st.just("replay")


def with_replays(frames):
    """The frames in order, each "replay" replaced by the frame before it (a replayed counter)."""
    last = None
    for f in frames:
        if f == "replay":
            if last is None:
                continue
            f = last
        last = f
        yield f


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(raw(PS_ID), raw(0x123), valid_state, replayed), min_size=1, max_size=300))
def test_simulator_side(frames):
    link = SimulatorLink(CFG, TrialSpec(2, "emergency-wet", 0), SIM)
    rx = RIG.receiver()
    for k, f in enumerate(with_replays(frames)):
        now = k * CFG.dt
        f.timestamp = now
        link.receive(f, now)
        msg, row = link.step(k * CFG.dt, now)
        cmd = rx.decode(msg)
        assert cmd is not None
        assert math.isfinite(cmd.torque_nm) and -PULL - 0.01 <= cmd.torque_nm <= LIMIT + 0.01
        if not cmd.enable:
            assert cmd.torque_nm == 0.0


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(raw(MC_ID), valid_cmd, replayed), min_size=1, max_size=300))
def test_plant_side(frames):
    plant = VirtualRig(CFG, TrialSpec(2, "emergency-wet", 0), load_protocol(CFG, node=NODE_RIG))
    for k, f in enumerate(with_replays(frames)):
        now = k * CFG.dt
        f.timestamp = now
        plant.receive(f, now, now)
        _, _, row = plant.step(now, now)
        assert math.isfinite(plant.torque_nm)
        assert -CFG.plant.pull_limit_nm <= plant.torque_nm <= CFG.plant.torque_limit_nm
        cmd = plant.guard.last_cmd
        if cmd is None or not cmd.enable:
            assert plant.torque_nm == 0.0
