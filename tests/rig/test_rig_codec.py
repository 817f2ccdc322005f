"""The rig frame codec against its spec: the DBC read by cantools, CRC-8/SAE-J1850, hw/README.md.

* every frame round-trips within half a DBC step;
* the compiled packer equals cantools byte for byte (hypothesis over the DBC ranges);
* the checksum is the catalogue CRC-8/SAE-J1850 (checked against crccheck), and the
  worked examples printed in hw/README.md are what the codec produces;
* the generated tables in hw/README.md match the DBC;
* a bad DBC is one RigError line; NaN / out-of-range values never become a frame;
* behaviour only: the cost per frame is measured by ``bbw_sim.bench.micro``
  (``bbw-sim bench``, or ``python -m bbw_sim.bench.micro``), never asserted here.
"""

from __future__ import annotations

import math

import cantools
import pytest
from conftest import DBC_PATH, REPO_ROOT
from crccheck.crc import Crc8SaeJ1850
from hypothesis import given, settings
from hypothesis import strategies as st

from bbw_sim.errors import RigError
from bbw_sim.phases import Phase
from bbw_sim.rig import dbc_table
from bbw_sim.rig import protocol as C

DBC = DBC_PATH
README = REPO_ROOT / "hw" / "README.md"


@pytest.fixture(scope="module")
def sim() -> C.RigProtocol:
    return C.RigProtocol.from_dbc(DBC, node=C.NODE_SIMULATOR)


@pytest.fixture(scope="module")
def rig() -> C.RigProtocol:
    return C.RigProtocol.from_dbc(DBC, node=C.NODE_RIG)


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC), database_format="dbc", strict=True)


def _half_step(proto: C.RigProtocol, frame: str, signal: str) -> float:
    sig = next(s for s in proto.layout(frame).signals if s.name == signal)
    return abs(sig.scale) / 2 + 1e-12


# --------------------------------------------------------------------------- ids and priorities
def test_ids_give_motor_command_the_highest_priority(sim):
    ids = {name: lay.frame_id for name, lay in sim.layouts.items()}
    assert ids["MotorCommand"] == min(ids.values())
    assert ids["PedalState"] == sorted(ids.values())[1]
    assert all(i <= C.STANDARD_ID_MAX for i in ids.values())
    assert sim.layout("MotorCommand").cycle_time_s == pytest.approx(0.001)
    assert sim.layout("PedalState").cycle_time_s == pytest.approx(0.001)
    assert sim.layout("VisualCue").cycle_time_s == pytest.approx(0.05)


def test_directions_follow_the_dbc(sim, rig):
    assert sim.receiver().frame_names == {"PedalState", "MotorFeedback", "RigFault", "RigStatus"}
    assert rig.receiver().frame_names == {
        "MotorCommand",
        "SimFault",
        "VisualCue",
    }  # the virtual plant drives on the cue
    assert sim.receiver(C.NODE_DISPLAY).frame_names == {"VisualCue"}


# --------------------------------------------------------------------------- round trips
@settings(max_examples=200, deadline=None)
@given(torque=st.floats(-200, 200), enable=st.booleans())
def test_motor_command_round_trip(sim, rig, torque, enable):
    rx = rig.receiver()
    got = rx.decode(sim.encode_motor_command(torque, enable))
    assert isinstance(got, C.MotorCommand)
    assert got.torque_nm == pytest.approx(torque, abs=_half_step(sim, "MotorCommand", "torque_nm"))
    assert got.enable is enable


@settings(max_examples=200, deadline=None)
@given(
    stroke=st.floats(-0.005, 0.12),
    force=st.none() | st.floats(-2000, 2000),
    flags=st.tuples(*[st.booleans()] * 5),
)
def test_pedal_state_round_trip(sim, rig, stroke, force, flags):
    rig_ok, end_stop, estop, motor_enabled, fault = flags
    msg = rig.encode_pedal_state(
        stroke, force, rig_ok=rig_ok, end_stop=end_stop, estop_pressed=estop, motor_enabled=motor_enabled, fault=fault
    )
    got = sim.receiver().decode(msg)
    assert isinstance(got, C.PedalState)
    assert got.stroke_m == pytest.approx(stroke, abs=_half_step(sim, "PedalState", "stroke_m"))
    if force is None:
        assert got.force_n is None and got.force_valid is False
    else:
        assert got.force_n == pytest.approx(force, abs=_half_step(sim, "PedalState", "force_n"))
        assert got.force_valid is True
    assert (got.rig_ok, got.end_stop, got.estop_pressed, got.motor_enabled, got.fault) == flags


@settings(max_examples=100, deadline=None)
@given(angle=st.floats(0, 3.1416), speed=st.floats(0, 100), phase=st.sampled_from(list(Phase)))
def test_visual_cue_round_trip(sim, angle, speed, phase):
    got = sim.receiver(C.NODE_DISPLAY).decode(sim.encode_visual_cue(angle, speed, phase))
    assert isinstance(got, C.VisualCue)
    assert got.visual_angle_rad == pytest.approx(angle, abs=_half_step(sim, "VisualCue", "visual_angle_rad"))
    assert got.speed_m_s == pytest.approx(speed, abs=_half_step(sim, "VisualCue", "speed_m_s"))
    assert got.phase is phase


@settings(max_examples=50, deadline=None)
@given(code=st.sampled_from(list(C.FaultCode)), active=st.booleans(), detail=st.integers(0, 65535))
def test_fault_round_trip_both_directions(sim, rig, code, active, detail):
    from_sim = rig.receiver().decode(sim.encode_fault(code, active, detail))
    from_rig = sim.receiver().decode(rig.encode_fault(code, active, detail))
    assert from_sim == C.Fault("Simulator", code, active, detail, from_sim.counter)
    assert from_rig == C.Fault("Rig", code, active, detail, from_rig.counter)
    assert sim.encode_fault(code).arbitration_id == sim.frame_id("SimFault")
    assert rig.encode_fault(code).arbitration_id == rig.frame_id("RigFault")


def test_rig_status_round_trip(sim, rig):
    got = sim.receiver().decode(rig.encode_rig_status(-40, 0, 255, 150.0))
    assert got == C.RigStatus(rig.version, -40, 0, 255, 150.0, got.counter)
    assert isinstance(got.motor_temperature_c, int)


def test_disable_frame_is_zero_torque_disabled_and_fresh(sim, rig):
    rx = rig.receiver()
    first, second = rx.decode(sim.disable_frame()), rx.decode(sim.disable_frame())
    assert first is not None and second is not None, rx.counts  # a new counter each time: never stale
    assert (first.torque_nm, first.enable) == (0.0, False)
    assert rx.counts.rejected == 0


def test_counter_advances_mod_16_per_frame_id(sim):
    proto = C.RigProtocol.from_dbc(DBC)
    counters = [
        proto.layout("MotorCommand").unpack(proto.encode_motor_command(1.0, True).data)[1]
        for _ in range(2 * C.COUNTER_MODULO)
    ]
    assert counters == [i % C.COUNTER_MODULO for i in range(2 * C.COUNTER_MODULO)]
    # another frame ID has its own counter
    assert proto.layout("VisualCue").unpack(proto.encode_visual_cue(0.1, 1.0, Phase.IDLE).data)[1] == 0


# --------------------------------------------------------------------------- refusing to encode
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 200.02, -200.02, 1e300])
def test_bad_torque_raises_and_consumes_no_counter(bad):
    proto = C.RigProtocol.from_dbc(DBC)
    with pytest.raises(ValueError, match="torque_nm"):
        proto.encode_motor_command(bad, True)
    assert proto.layout("MotorCommand").unpack(proto.encode_motor_command(0.0, False).data)[1] == 0


@pytest.mark.parametrize(
    "call",
    [
        lambda p: p.encode_pedal_state(math.nan),
        lambda p: p.encode_pedal_state(0.0, math.nan),
        lambda p: p.encode_pedal_state(0.13),
        lambda p: p.encode_pedal_state(-0.0051),
        lambda p: p.encode_pedal_state(0.0, 2000.1),
        lambda p: p.encode_visual_cue(math.nan, 1.0, Phase.IDLE),
        lambda p: p.encode_visual_cue(0.1, math.inf, Phase.IDLE),
        lambda p: p.encode_visual_cue(-0.1, 1.0, Phase.IDLE),
        lambda p: p.encode_visual_cue(0.1, 1.0, 9),
        lambda p: p.encode_fault(13),
        lambda p: p.encode_fault(C.FaultCode.ESTOP, detail=65536),
        lambda p: p.encode_rig_status(math.nan, 0, 0, 100.0),
        lambda p: p.encode_motor_command(1.0, 2),
        lambda p: p.encode_motor_command("1", True),
    ],
)
def test_nan_and_out_of_range_values_never_become_frames(sim, call):
    with pytest.raises(ValueError):
        call(sim)


def test_display_node_sends_no_fault():
    with pytest.raises(ValueError, match="no fault frame"):
        C.RigProtocol.from_dbc(DBC, node=C.NODE_DISPLAY).encode_fault(C.FaultCode.INTERNAL)


# --------------------------------------------------------------------------- the compiled packer == cantools
def _physical_strategy(sig: C.SignalLayout):
    if sig.kind == "bool":
        return st.booleans()
    if sig.kind == "enum":
        assert sig.enum is not None
        return st.sampled_from([m for m in sig.enum if sig.raw_min <= int(m) <= sig.raw_max])
    if sig.kind == "int":
        return st.integers(math.ceil(sig.minimum), math.floor(sig.maximum))
    return st.floats(sig.minimum, sig.maximum, allow_nan=False)


def _frame_values(layout: C.FrameLayout):
    payload = [s for s in layout.signals if s.name not in (C.COUNTER_SIGNAL, C.CHECKSUM_SIGNAL)]
    return st.fixed_dictionaries({s.name: _physical_strategy(s) for s in payload})


@pytest.mark.parametrize("frame", sorted(C.FRAME_TYPES))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_compiled_packer_equals_cantools_byte_for_byte(sim, db, frame, data):
    layout = sim.layout(frame)
    values = data.draw(_frame_values(layout))
    counter = data.draw(st.integers(0, C.COUNTER_MODULO - 1))
    ours = bytes(layout.pack_mapping(values, counter))
    msg = db.get_message_by_name(frame)
    plain = {k: (int(v) if isinstance(v, (bool, int)) else v) for k, v in values.items()}
    ref = bytearray(msg.encode({**plain, "counter": counter, "checksum": 0}, strict=True))
    ref[C.CHECKSUM_BYTE] = Crc8SaeJ1850.calc(bytes([msg.frame_id & 0xFF, msg.frame_id >> 8]) + bytes(ref[:7]))
    assert ours == bytes(ref)


@pytest.mark.parametrize("frame", sorted(C.FRAME_TYPES))
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_compiled_unpacker_equals_cantools(sim, db, frame, data):
    """In-range raw values decode exactly as cantools decodes them; any 8 bytes are refused
    exactly when cantools' decoded value lies outside the DBC min/max (or has no enum name)."""
    layout = sim.layout(frame)
    msg = db.get_message_by_name(frame)
    if data.draw(st.booleans()):
        payload = bytes(data.draw(st.binary(min_size=8, max_size=8)))
    else:
        raws = {s.name: data.draw(st.integers(s.raw_min, s.raw_max)) for s in layout.signals}
        payload = msg.encode(raws, scaling=False, strict=False)
    ref = msg.decode(payload, decode_choices=False)
    in_limits = all(
        s.minimum - abs(s.scale) * C.LIMIT_SLACK <= ref[s.name] <= s.maximum + abs(s.scale) * C.LIMIT_SLACK
        for s in layout.signals
    )
    got = layout.unpack(payload)
    if not in_limits:
        assert got is None
        return
    assert got is not None
    tup, counter = got
    assert counter == ref["counter"]
    for name, value in tup._asdict().items():
        if name == "sender":
            assert value == layout.sender
        elif name == "force_n" and not ref["force_valid"]:
            assert value is None
        else:
            assert value == ref[name], name  # exact: same formula as cantools
            assert type(value) is not float or type(ref[name]) is float


# --------------------------------------------------------------------------- checksum
def test_crc8_sae_j1850_catalogue_check_value():
    assert C.crc8_sae_j1850(b"123456789") == C.CRC8_CHECK_VALUE == Crc8SaeJ1850.calc(b"123456789")


@settings(max_examples=200, deadline=None)
@given(frame_id=st.integers(0, C.STANDARD_ID_MAX), data=st.binary(min_size=8, max_size=8))
def test_frame_checksum_is_crc8_over_id_then_bytes_0_to_6(frame_id, data):
    ref = Crc8SaeJ1850.calc(bytes([frame_id & 0xFF, frame_id >> 8]) + data[:7])
    assert C.crc8_frame(frame_id, data) == ref


README_EXAMPLES = [
    # (frame, encoder call after advancing the counter n times, bytes as printed in hw/README.md)
    ("MotorCommand", 0, lambda p: p.encode_motor_command(12.34, True, session=0x1234), "d2 04 01 34 12 00 00 4b"),
    ("PedalState", 5, lambda p: p.encode_pedal_state(0.0425, 215.3, motor_enabled=True), "04 a6 00 69 08 19 05 77"),
    ("MotorCommand", 1, lambda p: (setattr(p, "session", 0x1234), p.disable_frame())[1], "00 00 00 34 12 00 01 45"),
]


@pytest.mark.parametrize("frame,skip,call,expected", README_EXAMPLES)
def test_readme_worked_examples(frame, skip, call, expected):
    proto = C.RigProtocol.from_dbc(DBC)
    proto._tx_counter[proto.frame_id(frame)] = skip
    msg = call(proto)
    assert msg.data.hex(" ") == expected
    assert f"`{expected}`" in README.read_text(encoding="utf-8")
    assert (msg.arbitration_id, msg.is_extended_id, msg.dlc) == (proto.frame_id(frame), False, 8)


def test_readme_tables_match_the_dbc(sim):
    generated = dbc_table.markdown(sim)
    assert dbc_table.readme_section(README.read_text(encoding="utf-8")) == generated, (
        "hw/README.md is out of date: run .venv/bin/python -m bbw_sim.rig.dbc_table --update"
    )


def test_bus_load_arithmetic():
    nominal, worst = dbc_table.frame_bits(8)
    assert (nominal, worst) == (111, 135)  # 47 + 64 bits; + floor((34 + 64 - 1) / 4) = 24 stuff bits


# --------------------------------------------------------------------------- a bad DBC is one RigError line
def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


def test_missing_dbc(tmp_path):
    with pytest.raises(RigError) as e:
        C.RigProtocol.from_dbc(tmp_path / "nope.dbc")
    assert "DBC not found" in _one_line(e) and "nope.dbc" in str(e.value)


def test_garbage_dbc(tmp_path):
    p = tmp_path / "bad.dbc"
    p.write_text("this is not a DBC file {{{\n")
    with pytest.raises(RigError) as e:
        C.RigProtocol.from_dbc(p)
    assert "DBC invalid" in _one_line(e) and "bad.dbc" in str(e.value)


@pytest.mark.parametrize(
    "edit,why",
    [
        (lambda t: t.replace("SG_ enable : 16|1@1+", "SG_ enable : 16|1@0+"), "little-endian"),
        (lambda t: t.replace('VAL_ 48 phase 0 "idle"', 'VAL_ 48 phase 0 "waiting"'), "does not match"),
        (
            lambda t: t.replace(
                'SG_ counter : 48|4@1+ (1,0) [0|15] "" Rig\n SG_ checksum : 56|8@1+ (1,0) [0|255] "" Rig\n\nBO_ 17',
                'SG_ counter : 48|3@1+ (1,0) [0|7] "" Rig\n SG_ checksum : 56|8@1+ (1,0) [0|255] "" Rig\n\nBO_ 17',
                1,
            ),
            "'counter' must be",
        ),
        (lambda t: t.replace(' SG_ force_valid : 43|1@1+ (1,0) [0|1] "" Simulator\n', ""), "do not match"),
        (lambda t: t.replace("BO_ 48 VisualCue: 8 Simulator", "BO_ 48 VisualCue: 7 Simulator"), None),
        (lambda t: t.replace('VERSION "2"', 'VERSION "one"'), "VERSION"),
        (lambda t: t.replace("BO_ 64 RigStatus", "BO_ 1088 RigStatusX"), "missing messages RigStatus"),
    ],
)
def test_dbc_that_disagrees_with_the_codec_is_refused(tmp_path, edit, why):
    text = DBC.read_text()
    changed = edit(text)
    assert changed != text
    p = tmp_path / "pedal_rig.dbc"
    p.write_text(changed)
    with pytest.raises(RigError) as e:
        C.RigProtocol.from_dbc(p)
    msg = _one_line(e)
    assert str(p) in msg
    if why:
        assert why in msg
