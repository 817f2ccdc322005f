"""The receive-side validator against hw/README.md ("Checksum", "Counter"), fuzzed with hypothesis.

Whatever arrives, the validator never raises, never returns a value outside the
DBC limits, and counts every frame on one of its IDs exactly once: accepted or
rejected for one reason.  Unrelated IDs are ignored and counted (what ignoring one
costs is measured by ``bbw_sim.bench.micro``, not asserted here).
"""

from __future__ import annotations

import math
import struct
import time

import can
import pytest
from conftest import DBC_PATH
from hypothesis import given, settings
from hypothesis import strategies as st

from bbw_sim.rig import protocol as C

DBC = DBC_PATH
#: A flood of unrelated frames: 10 kHz for a second.
FLOOD_FRAMES = 10_000


def _protos():
    return C.RigProtocol.from_dbc(DBC, node=C.NODE_SIMULATOR), C.RigProtocol.from_dbc(DBC, node=C.NODE_RIG)


SIM, RIG = _protos()
OUR_IDS = sorted(lay.frame_id for lay in SIM.layouts.values())


def _msg(frame_id: int, data: bytes, **kw) -> can.Message:
    return can.Message(
        arbitration_id=frame_id, data=data, is_extended_id=kw.pop("is_extended_id", False), check=False, **kw
    )


def _with_checksum(frame_id: int, data: bytes) -> bytes:
    d = bytearray(data)
    d[C.CHECKSUM_BYTE] = C.crc8_frame(frame_id, d)
    return bytes(d)


def _assert_within_dbc_limits(frame) -> None:
    lay = next(
        lay
        for lay in SIM.layouts.values()
        if lay.tuple_type is type(frame) and (not isinstance(frame, C.Fault) or lay.sender == frame.sender)
    )
    values = frame._asdict()
    for sig in lay.signals:
        if sig.name == C.CHECKSUM_SIGNAL:
            continue
        v = values[sig.name]
        if v is None:  # force_n without force_valid
            assert sig.name == "force_n" and not values["force_valid"]
            continue
        v = float(v)
        assert math.isfinite(v), (sig.name, v)
        slack = abs(sig.scale) * C.LIMIT_SLACK
        assert sig.minimum - slack <= v <= sig.maximum + slack, (lay.name, sig.name, v)


def _validators():
    return [SIM.receiver(C.NODE_SIMULATOR), SIM.receiver(C.NODE_RIG), SIM.receiver(C.NODE_DISPLAY)]


# --------------------------------------------------------------------------- arbitrary frames
frames = st.builds(
    lambda fid, data, ext, rtr, fd, err, dlc: (fid, data, ext, rtr, fd, err, dlc),
    st.sampled_from(OUR_IDS) | st.integers(0, C.STANDARD_ID_MAX),
    st.binary(min_size=0, max_size=12),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.booleans(),
    st.none() | st.integers(0, 15),
)


@settings(max_examples=500, deadline=None)
@given(batch=st.lists(frames, min_size=1, max_size=20), fix_crc=st.booleans())
def test_arbitrary_frames_never_raise_and_never_decode_out_of_limits(batch, fix_crc):
    for rx in _validators():
        for fid, data, ext, rtr, fd, err, dlc in batch:
            if fix_crc and len(data) == 8:
                data = _with_checksum(fid, data)
            msg = _msg(
                fid,
                data,
                is_extended_id=ext,
                is_remote_frame=rtr,
                is_fd=fd,
                is_error_frame=err,
                dlc=len(data) if dlc is None else dlc,
            )
            before = rx.counts.accepted + rx.counts.rejected + rx.counts.ignored
            got = rx.decode(msg)
            after = rx.counts.accepted + rx.counts.rejected + rx.counts.ignored
            assert after == before + 1  # every frame counted exactly once
            if got is not None:
                assert fid in rx.frame_ids and not ext and not rtr and not fd and not err and len(data) == 8
                _assert_within_dbc_limits(got)


@settings(max_examples=300, deadline=None)
@given(fid=st.sampled_from(OUR_IDS), data=st.binary(min_size=8, max_size=8))
def test_random_payload_with_valid_checksum_is_in_limits_or_counted_out_of_range(fid, data):
    layout = next(lay for lay in SIM.layouts.values() if lay.frame_id == fid)
    rx = SIM.receiver(min(layout.receivers))
    got = rx.decode(_msg(fid, _with_checksum(fid, data)))
    if got is None:
        assert rx.counts.out_of_range == 1, rx.counts
    else:
        _assert_within_dbc_limits(got)
        assert rx.counts.accepted == 1


# --------------------------------------------------------------------------- each rejection reason
def _valid_pedal_state(proto: C.RigProtocol | None = None) -> can.Message:
    return (proto or C.RigProtocol.from_dbc(DBC, node=C.NODE_RIG)).encode_pedal_state(0.05, 100.0, motor_enabled=True)


@settings(max_examples=200, deadline=None)
@given(bit=st.integers(0, 63))
def test_any_single_bit_error_is_a_bad_checksum(bit):
    msg = _valid_pedal_state()
    data = bytearray(msg.data)
    data[bit // 8] ^= 1 << (bit % 8)
    rx = SIM.receiver()
    assert rx.decode(_msg(msg.arbitration_id, bytes(data))) is None
    assert rx.counts.bad_checksum == 1 and rx.counts.rejected == 1
    assert rx.counts.last_rejected_id == msg.arbitration_id


@settings(max_examples=100, deadline=None)
@given(length=st.integers(0, 12).filter(lambda n: n != 8))
def test_wrong_length_is_rejected(length):
    msg = _valid_pedal_state()
    data = (bytes(msg.data) * 2)[:length]
    rx = SIM.receiver()
    assert rx.decode(_msg(msg.arbitration_id, data)) is None
    assert rx.counts.bad_length == 1


def test_wrong_dlc_with_8_bytes_is_rejected():
    msg = _valid_pedal_state()
    rx = SIM.receiver()
    assert rx.decode(_msg(msg.arbitration_id, bytes(msg.data), dlc=7)) is None
    assert rx.counts.bad_length == 1


@pytest.mark.parametrize("kw", [{"is_remote_frame": True}, {"is_fd": True}, {"is_error_frame": True}])
def test_remote_fd_and_error_frames_on_our_ids_are_rejected(kw):
    msg = _valid_pedal_state()
    rx = SIM.receiver()
    assert rx.decode(_msg(msg.arbitration_id, bytes(msg.data), **kw)) is None
    assert rx.counts.bad_format == 1


def test_extended_id_with_our_number_is_an_unrelated_frame():
    msg = _valid_pedal_state()
    rx = SIM.receiver()
    assert rx.decode(_msg(msg.arbitration_id, bytes(msg.data), is_extended_id=True)) is None
    assert rx.counts.ignored == 1 and rx.counts.rejected == 0


@pytest.mark.parametrize(
    "pattern",
    [
        struct.pack("<d", math.nan),
        struct.pack("<d", math.inf),
        struct.pack("<ff", math.nan, math.nan),
        b"\xff" * 8,
        b"\x7f\xff\xff\x7f\xff\x7f\xff\xff",
    ],
)
@pytest.mark.parametrize("frame", ["PedalState", "RigStatus", "RigFault"])
def test_float_bit_patterns_cannot_smuggle_nan(pattern, frame):
    fid = SIM.frame_id(frame)
    for data, reason in ((pattern, "bad_checksum"), (_with_checksum(fid, pattern), None)):
        rx = SIM.receiver()
        got = rx.decode(_msg(fid, data))
        if got is not None:
            _assert_within_dbc_limits(got)
        elif reason:
            assert getattr(rx.counts, reason) == 1 or rx.counts.out_of_range == 1
    # and a raw 0xFFFFFF stroke (-1 um) is fine, while 0x7FFFFF (8.4 m) is out of range
    rx = SIM.receiver()
    proto = C.RigProtocol.from_dbc(DBC, node=C.NODE_RIG)
    good = bytearray(proto.encode_pedal_state(0.0).data)
    good[0:3] = b"\xff\xff\x7f"
    assert rx.decode(_msg(SIM.frame_id("PedalState"), _with_checksum(SIM.frame_id("PedalState"), bytes(good)))) is None
    assert rx.counts.out_of_range == 1


def test_undefined_enum_value_is_out_of_range():
    proto = C.RigProtocol.from_dbc(DBC)
    data = bytearray(proto.encode_visual_cue(0.1, 10.0, 0).data)
    data[5] = 9  # phase 9 has no name
    rx = SIM.receiver(C.NODE_DISPLAY)
    assert rx.decode(_msg(SIM.frame_id("VisualCue"), _with_checksum(SIM.frame_id("VisualCue"), bytes(data)))) is None
    assert rx.counts.out_of_range == 1


# --------------------------------------------------------------------------- counters
def test_replayed_frame_is_stale():
    rig = C.RigProtocol.from_dbc(DBC, node=C.NODE_RIG)
    rx = SIM.receiver()
    a, b = rig.encode_pedal_state(0.01), rig.encode_pedal_state(0.02)
    assert rx.decode(a) is not None
    assert rx.decode(a) is None  # the same frame again (stuck transmit buffer)
    assert rx.decode(b) is not None
    assert rx.decode(a) is None  # an old frame
    assert rx.counts.stale_counter == 2 and rx.counts.accepted == 2


@settings(max_examples=300, deadline=None)
@given(steps=st.lists(st.integers(0, C.COUNTER_MODULO - 1), min_size=1, max_size=40))
def test_counter_rule(steps):
    """Model of hw/README.md "Counter": accept steps 1..7 from the last accepted counter."""
    rig = C.RigProtocol.from_dbc(DBC, node=C.NODE_RIG)
    fid = rig.frame_id("PedalState")
    rx = SIM.receiver()
    counter, last, expected_lost = 0, None, 0
    for step in steps:
        counter = (counter + step) % C.COUNTER_MODULO
        rig._tx_counter[fid] = counter
        got = rx.decode(rig.encode_pedal_state(0.0))
        if last is None:
            accept = True
        else:
            d = (counter - last) % C.COUNTER_MODULO
            accept = 1 <= d <= C.MAX_COUNTER_STEP
            expected_lost += d - 1 if accept else 0
        assert (got is not None) == accept, (counter, last)
        if accept:
            last = counter
    assert rx.counts.lost == expected_lost
    assert rx.counts.accepted + rx.counts.stale_counter == len(steps)


def test_resync_accepts_any_counter_after_a_watchdog():
    rig = C.RigProtocol.from_dbc(DBC, node=C.NODE_RIG)
    rx = SIM.receiver()
    frames = [rig.encode_pedal_state(0.0) for _ in range(10)]
    assert rx.decode(frames[9]) is not None
    assert rx.decode(frames[5]) is None  # 4 behind (step 12): stale
    rx.resync()
    assert rx.decode(frames[5]) is not None


def test_rejected_frame_does_not_move_the_counter_reference():
    rig = C.RigProtocol.from_dbc(DBC, node=C.NODE_RIG)
    rx = SIM.receiver()
    a, b, c = (rig.encode_pedal_state(0.0) for _ in range(3))
    assert rx.decode(a) is not None
    corrupt = bytearray(b.data)
    corrupt[0] ^= 1
    assert rx.decode(_msg(b.arbitration_id, bytes(corrupt))) is None
    assert rx.decode(c) is not None  # step 2 from a: one frame lost
    assert rx.counts.lost == 1


# --------------------------------------------------------------------------- ignored, not rejected
def test_flood_of_unrelated_frames_is_ignored_and_counted():
    """Every unrelated frame is counted as ignored, none rejected or decoded (its cost: microbench)."""
    rx = SIM.receiver()
    ours = set(OUR_IDS)
    junk = [_msg(i, bytes(8)) for i in range(0x100, 0x7FF) if i not in ours][:200]
    t0 = time.perf_counter()
    decoded = [rx.decode(junk[k % len(junk)]) for k in range(FLOOD_FRAMES)]
    per_frame_us = (time.perf_counter() - t0) / FLOOD_FRAMES * 1e6
    print(f"\n  unrelated frame ignored in {per_frame_us:.3f} us (reported, not asserted)")
    assert decoded == [None] * FLOOD_FRAMES
    assert rx.counts.ignored == FLOOD_FRAMES and rx.counts.rejected == 0 and rx.counts.accepted == 0


def test_counts_as_dict():
    rx = SIM.receiver()
    rx.decode(_msg(SIM.frame_id("PedalState"), b"\x00" * 3))
    d = rx.counts.as_dict()
    assert d["bad_length"] == 1 and d["rejected"] == 1 and d["accepted"] == 0
