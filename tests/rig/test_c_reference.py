"""The reference C rig guard (hw/c/) against the Python one (bbw_sim/rig/guard.py), frame by frame.

The codec is generated from the DBC with ``cantools generate_c_source`` into a
temporary folder, compiled with hw/c/bbw_rig_guard.c into a shared library
(gcc -std=c99 -Wall -Wextra -Werror) and loaded with ctypes.  Every vector (a
genuine 1 kHz stream, each attack of tests/rig/test_rig_rules.py, over-torque both ways, watchdog
and re-arm, slew ramps, DBC range boundaries, seeded random mixes) is fed to a
:class:`CommandGuard` built as the plant builds it and to the C guard; after
every frame the acceptance must agree, after every tick the applied torque (to
1e-9 N*m), the latched fault, the onsets and clears, the session, the command
counter, the PedalState bits and the receive counts.  Under ``CI=true`` a
missing gcc or cantools is a failure; elsewhere the tests skip.
"""

from __future__ import annotations

import ctypes
import importlib.util
import math
import random
import shutil
import subprocess
import sys
from dataclasses import dataclass, field

import can
import pytest
from conftest import REPO_ROOT, _skip_or_fail

from bbw_sim.config import load_config
from bbw_sim.rig.bus import load_protocol
from bbw_sim.rig.guard import (
    BAD_FRAME_REJECTS,
    BAD_FRAME_WINDOW_S,
    RATE_SLACK_FRAMES,
    RATE_WINDOW_PERIODS,
    CommandGuard,
    RigLimits,
)
from bbw_sim.rig.protocol import (
    COUNTER_MODULO,
    CRC8_CHECK_VALUE,
    CRC8_INIT,
    CRC8_POLY,
    CRC8_XOR_OUT,
    MAX_COUNTER_STEP,
    NODE_RIG,
    NODE_SIMULATOR,
    FaultCode,
    RigProtocol,
    TrialPhase,
    crc8_frame,
    crc8_sae_j1850,
)

HW_C = REPO_ROOT / "hw" / "c"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-shared", "-fPIC"]
TORQUE_TOL_NM = 1e-9
# Time bases of the runs: the tick clock (``now``) and the bus clock (frame timestamps) differ,
# as in the plant (monotonic clock vs kernel receive stamps); rounding differs with the magnitude.
BASES = ((0.0, 0.0), (12345.678, 1.7e9 + 0.123))
# Each vector runs on both bases with R4 measured from the receive stamps (the plant's way: the stamp
# offset set to the tick clock minus the bus clock), and once with no offset (a command counts as
# received at the tick that reads it: the guard's default, and what tests/support/inproc.py relies on).
RUNS = tuple((now0, ts0, now0 - ts0) for now0, ts0 in BASES) + ((BASES[0][0], BASES[0][1], None),)
MAX_ONSETS = 8
RX_ACCEPTED, RX_OTHER_SESSION, RX_IGNORED, RX_FOREIGN = 0, 1, 2, 8
CAN_EXTENDED, CAN_REMOTE, CAN_ERROR, CAN_FD = 0x01, 0x02, 0x04, 0x08
TOTALS = {"vectors": 0, "ticks": 0, "frames": 0, "onsets": 0}


# --------------------------------------------------------------------------- building the C guard
class Limits(ctypes.Structure):
    _fields_ = [
        ("torque_limit_nm", ctypes.c_double),
        ("pull_limit_nm", ctypes.c_double),
        ("max_slew_nm_per_s", ctypes.c_double),
        ("watchdog_s", ctypes.c_double),
    ]


class Frame(ctypes.Structure):
    _fields_ = [
        ("id", ctypes.c_uint32),
        ("flags", ctypes.c_uint8),
        ("dlc", ctypes.c_uint8),
        ("len", ctypes.c_uint8),
        ("data", ctypes.c_uint8 * 8),
        ("timestamp_s", ctypes.c_double),
    ]


class Onset(ctypes.Structure):
    _fields_ = [("code", ctypes.c_uint8), ("detail", ctypes.c_uint16)]


class Tick(ctypes.Structure):
    _fields_ = [
        ("torque_nm", ctypes.c_double),
        ("fault_code", ctypes.c_uint8),
        ("latched", ctypes.c_bool),
        ("watchdog", ctypes.c_bool),
        ("fault_active", ctypes.c_bool),
        ("motor_enabled", ctypes.c_bool),
        ("session", ctypes.c_uint16),
        ("command_counter", ctypes.c_uint8),
        ("n_onsets", ctypes.c_uint8),
        ("onsets", Onset * MAX_ONSETS),
        ("n_cleared", ctypes.c_uint8),
        ("cleared", ctypes.c_uint8 * 1),
    ]


COUNT_FIELDS = (
    "accepted",
    "ignored",
    "lost",
    "bad_format",
    "bad_length",
    "bad_checksum",
    "stale_counter",
    "out_of_range",
)


class Counts(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint32) for n in COUNT_FIELDS] + [("last_rejected_id", ctypes.c_int32)]


# What the test reads from the C side that is not a function: sizes, offsets and the #defines.
SHIM = r"""
#include <stddef.h>
#include "bbw_rig_guard.h"
#define N(x) (double)(x)
size_t shim_sizeof_guard(void) { return sizeof(struct bbw_rig_guard); }
int shim_held(const struct bbw_rig_guard *g) { return g->held; }
unsigned shim_held_ticks(const struct bbw_rig_guard *g) { return g->held_ticks; }
void shim_layout(size_t *o) {
    o[0] = sizeof(struct bbw_can_frame); o[1] = offsetof(struct bbw_can_frame, timestamp_s);
    o[2] = sizeof(struct bbw_rig_tick); o[3] = offsetof(struct bbw_rig_tick, onsets);
    o[4] = offsetof(struct bbw_rig_tick, n_cleared); o[5] = offsetof(struct bbw_rig_tick, session);
    o[6] = sizeof(struct bbw_rx_counts); o[7] = sizeof(struct bbw_rig_limits);
    o[8] = sizeof(struct bbw_fault_onset); o[9] = offsetof(struct bbw_can_frame, data);
}
void shim_constants(double *o) {
    double v[] = {N(BBW_RATE_WINDOW_PERIODS), N(BBW_RATE_SLACK_FRAMES), N(BBW_BAD_FRAME_REJECTS),
        BBW_BAD_FRAME_WINDOW_S, BBW_DEFAULT_TORQUE_LIMIT_NM, BBW_DEFAULT_PULL_LIMIT_NM,
        BBW_DEFAULT_MAX_SLEW_NM_PER_S, BBW_DEFAULT_WATCHDOG_S, BBW_DEFAULT_DT_S, N(BBW_RIG_GUARD_DBC_VERSION),
        N(BBW_COUNTER_MODULO), N(BBW_MAX_COUNTER_STEP), N(BBW_CRC8_POLY), N(BBW_CRC8_INIT),
        N(BBW_CRC8_XOR_OUT), N(BBW_CRC8_CHECK_VALUE), N(BBW_FAULT_NONE), N(BBW_FAULT_WATCHDOG),
        N(BBW_FAULT_BAD_FRAME), N(BBW_FAULT_OVER_TORQUE), N(BBW_FAULT_SECOND_SENDER), N(BBW_MAX_ONSETS)};
    size_t i;
    for (i = 0; i < sizeof v / sizeof v[0]; i++) o[i] = v[i];
}
"""
CONSTANT_NAMES = (
    "RATE_WINDOW_PERIODS",
    "RATE_SLACK_FRAMES",
    "BAD_FRAME_REJECTS",
    "BAD_FRAME_WINDOW_S",
    "TORQUE_LIMIT_NM",
    "PULL_LIMIT_NM",
    "MAX_SLEW_NM_PER_S",
    "WATCHDOG_S",
    "DT_S",
    "DBC_VERSION",
    "COUNTER_MODULO",
    "MAX_COUNTER_STEP",
    "CRC8_POLY",
    "CRC8_INIT",
    "CRC8_XOR_OUT",
    "CRC8_CHECK_VALUE",
    "NONE",
    "WATCHDOG",
    "BAD_FRAME",
    "OVER_TORQUE",
    "SECOND_SENDER",
    "MAX_ONSETS",
)


def _unavailable(why: str) -> None:
    _skip_or_fail(f"{why}; the C reference guard must be tested in CI")


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    gcc = shutil.which("gcc")
    if gcc is None:
        _unavailable("gcc not found on PATH")
    if importlib.util.find_spec("cantools") is None:
        _unavailable("cantools is not installed")
    out = tmp_path_factory.mktemp("hw-c")
    dbc = load_config(rig="ci").files["dbc"]
    gen = subprocess.run(
        [
            sys.executable,
            "-m",
            "cantools",
            "generate_c_source",
            "--database-name",
            "pedal_rig",
            "--use-round",
            str(dbc),
            "-o",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert gen.returncode == 0, f"cantools generate_c_source failed:\n{gen.stdout}\n{gen.stderr}"
    assert (out / "pedal_rig.h").is_file() and (out / "pedal_rig.c").is_file()
    (out / "shim.c").write_text(SHIM)
    so = out / "libbbw_rig_guard.so"
    cmd = [
        gcc,
        *CFLAGS,
        f"-I{HW_C}",
        f"-I{out}",
        str(HW_C / "bbw_rig_guard.c"),
        str(out / "pedal_rig.c"),
        str(out / "shim.c"),
        "-o",
        str(so),
        "-lm",
    ]
    cc = subprocess.run(cmd, capture_output=True, text=True)
    assert cc.returncode == 0, f"{' '.join(cmd)}\n{cc.stderr}"
    L = ctypes.CDLL(str(so))
    L.bbw_crc8_sae_j1850.restype = ctypes.c_uint8
    L.bbw_crc8_sae_j1850.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    L.bbw_crc8_frame.restype = ctypes.c_uint8
    L.bbw_crc8_frame.argtypes = [ctypes.c_uint32, ctypes.c_char_p]
    L.bbw_counter_accepts.restype = ctypes.c_bool
    L.bbw_counter_accepts.argtypes = [ctypes.c_uint, ctypes.c_uint]
    L.bbw_rig_guard_init.restype = ctypes.c_int
    L.bbw_rig_guard_init.argtypes = [ctypes.c_void_p, ctypes.POINTER(Limits), ctypes.c_double]
    L.bbw_rig_guard_receive.restype = ctypes.c_int
    L.bbw_rig_guard_receive.argtypes = [ctypes.c_void_p, ctypes.POINTER(Frame), ctypes.c_double, ctypes.c_void_p]
    L.bbw_rig_guard_step.restype = ctypes.c_double
    L.bbw_rig_guard_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(Tick)]
    L.bbw_rig_guard_trip.restype = None
    L.bbw_rig_guard_trip.argtypes = [ctypes.c_void_p, ctypes.c_uint8, ctypes.c_uint16]
    L.bbw_rig_guard_receives.restype = ctypes.c_bool
    L.bbw_rig_guard_receives.argtypes = [ctypes.c_uint32]
    L.bbw_rig_guard_sends.restype = ctypes.c_bool
    L.bbw_rig_guard_sends.argtypes = [ctypes.c_uint32]
    L.bbw_rig_guard_set_stamp_offset.restype = None
    L.bbw_rig_guard_set_stamp_offset.argtypes = [ctypes.c_void_p, ctypes.c_double]
    L.bbw_rig_guard_counts.restype = ctypes.POINTER(Counts)
    L.bbw_rig_guard_counts.argtypes = [ctypes.c_void_p]
    L.shim_sizeof_guard.restype = ctypes.c_size_t
    L.shim_held.restype = ctypes.c_int
    L.shim_held.argtypes = [ctypes.c_void_p]
    L.shim_held_ticks.restype = ctypes.c_uint
    L.shim_held_ticks.argtypes = [ctypes.c_void_p]
    L.shim_layout.argtypes = [ctypes.POINTER(ctypes.c_size_t)]
    L.shim_constants.argtypes = [ctypes.POINTER(ctypes.c_double)]
    layout = (ctypes.c_size_t * 10)()
    L.shim_layout(layout)
    mine = (
        ctypes.sizeof(Frame),
        Frame.timestamp_s.offset,
        ctypes.sizeof(Tick),
        Tick.onsets.offset,
        Tick.n_cleared.offset,
        Tick.session.offset,
        ctypes.sizeof(Counts),
        ctypes.sizeof(Limits),
        ctypes.sizeof(Onset),
        Frame.data.offset,
    )
    assert tuple(layout) == mine, "the ctypes mirror of bbw_rig_guard.h is out of date"
    return L


@pytest.fixture(scope="module")
def cfg():
    return load_config(rig="ci")


# --------------------------------------------------------------------------- running both guards
def _c_frame(msg: can.Message) -> Frame:
    f = Frame()
    f.id = msg.arbitration_id
    f.flags = (
        (CAN_EXTENDED if msg.is_extended_id else 0)
        | (CAN_REMOTE if msg.is_remote_frame else 0)
        | (CAN_ERROR if msg.is_error_frame else 0)
        | (CAN_FD if msg.is_fd else 0)
    )
    f.dlc = msg.dlc
    data = bytes(msg.data or b"")
    f.len = min(len(data), 255)
    for i, b in enumerate(data[:8]):
        f.data[i] = b
    f.timestamp_s = msg.timestamp
    return f


@dataclass
class Vector:
    """Ticks (index k, frames as (fraction of the tick at which each arrived, message)); optional
    rig-side faults (k -> code) latched by the firmware itself before that tick's frames, and
    receive timestamps given outright (id(message) -> s after the bus clock's base).  With
    ``take_events`` False the Python guard's events are never taken (each tick's are read off
    the end of its ever-growing lists), as a caller that does not report RigFault frames."""

    name: str
    ticks: list[tuple[int, list[tuple[float, can.Message]]]] = field(default_factory=list)
    trips: dict[int, FaultCode] = field(default_factory=dict)
    stamps: dict[int, float] = field(default_factory=dict)
    take_events: bool = True
    #: tick -> s the bus clock has been stepped back by from that tick on (a caller that resamples
    #: its stamp offset every tick, as the plant does, follows the step)
    clock_back: dict[int, float] = field(default_factory=dict)

    def add(self, k: int, *frames: tuple[float, can.Message]) -> None:
        self.ticks.append((k, list(frames)))


@dataclass
class Trace:
    """What the Python guard did, per tick, for the vectors' own sanity checks."""

    torque: list[float] = field(default_factory=list)
    code: list[int] = field(default_factory=list)
    onsets: list[list[tuple[int, int]]] = field(default_factory=list)
    cleared: list[list[int]] = field(default_factory=list)
    session: list[int] = field(default_factory=list)
    held: list[bool] = field(default_factory=list)  # R1b: the tick held (more than one command)

    def codes(self) -> list[int]:
        return [c for tick in self.onsets for c, _ in tick]


def run_both(
    lib, cfg, vec: Vector, base_now: float = 0.0, base_ts: float = 0.0, stamp_offset_s: float | None = None
) -> Trace:
    dt = cfg.dt
    limits = RigLimits.from_plant(cfg.plant)
    py = CommandGuard(load_protocol(cfg, node=NODE_RIG), limits, dt)
    cg = ctypes.create_string_buffer(lib.shim_sizeof_guard())
    assert (
        lib.bbw_rig_guard_init(
            cg,
            ctypes.byref(
                Limits(limits.torque_limit_nm, limits.pull_limit_nm, limits.max_slew_nm_per_s, limits.watchdog_s)
            ),
            dt,
        )
        == 0
    )
    if stamp_offset_s is not None:
        py.stamp_offset_s = stamp_offset_s
        lib.bbw_rig_guard_set_stamp_offset(cg, stamp_offset_s)
    counts = lib.bbw_rig_guard_counts(cg).contents
    tick = Tick()
    trace = Trace()
    nframes = 0
    n_onsets = n_cleared = 0  # events already compared (take_events False)
    for k, frames in vec.ticks:
        now = base_now + k * dt
        where = f"vector {vec.name!r}, base {base_now}/{base_ts}, offset {stamp_offset_s}, tick {k}"
        if stamp_offset_s is not None and k in vec.clock_back:
            py.stamp_offset_s = stamp_offset_s + vec.clock_back[k]
            lib.bbw_rig_guard_set_stamp_offset(cg, py.stamp_offset_s)
        if k in vec.trips:
            py._trip(vec.trips[k])
            lib.bbw_rig_guard_trip(cg, int(vec.trips[k]), 0)
        for i, (frac, msg) in enumerate(sorted(frames, key=lambda fm: fm[0])):
            off = vec.stamps.get(id(msg))
            msg.timestamp = base_ts + (k - 1 + frac) * dt if off is None else base_ts + off
            p = py.receive(msg, now)
            c = lib.bbw_rig_guard_receive(cg, ctypes.byref(_c_frame(msg)), now, None)
            assert (p is not None) == (c in (RX_ACCEPTED, RX_OTHER_SESSION)), (
                f"{where}, frame {i} {msg}: Python {p!r}, C result {c}"
            )
            foreign = msg.arbitration_id in py.own_ids and not msg.is_extended_id
            assert (c == RX_FOREIGN) == foreign, f"{where}, frame {i} {msg}: C result {c}"
            nframes += 1
        pc = py.rx.counts
        assert [getattr(counts, n) for n in COUNT_FIELDS] == [getattr(pc, n) for n in COUNT_FIELDS], where
        assert counts.last_rejected_id == pc.last_rejected_id, where
        p_torque = py.step(now)
        if vec.take_events:
            ev = py.take_events()
            new_onsets, new_cleared = ev.onsets, ev.cleared
        else:
            ev = py._events  # never taken: this tick's events are the newest entries
            new_onsets, new_cleared = ev.onsets[n_onsets:], ev.cleared[n_cleared:]
            n_onsets, n_cleared = len(ev.onsets), len(ev.cleared)
        c_torque = lib.bbw_rig_guard_step(cg, now, ctypes.byref(tick))
        p_onsets = [(int(code), int(detail)) for code, detail in new_onsets]
        c_onsets = [(tick.onsets[i].code, tick.onsets[i].detail) for i in range(tick.n_onsets)]
        p_state = dict(
            code=int(py.code),
            latched=py.latched,
            watchdog=py.watchdog,
            fault=py.fault_active,
            motor_enabled=py.applying,
            session=py.session or 0,
            counter=py.applied_counter,
            onsets=p_onsets,
            cleared=[int(c) for c in new_cleared],
        )
        c_state = dict(
            code=tick.fault_code,
            latched=tick.latched,
            watchdog=tick.watchdog,
            fault=tick.fault_active,
            motor_enabled=tick.motor_enabled,
            session=tick.session,
            counter=tick.command_counter,
            onsets=c_onsets,
            cleared=[tick.cleared[i] for i in range(tick.n_cleared)],
        )
        assert abs(p_torque - c_torque) <= TORQUE_TOL_NM and tick.torque_nm == c_torque, (
            f"{where}: torque Python {p_torque!r} N*m, C {c_torque!r} N*m"
        )
        assert c_state == p_state, f"{where}: Python {p_state} != C {c_state}"
        assert (bool(lib.shim_held(cg)), lib.shim_held_ticks(cg)) == (py.held, py.held_ticks), f"{where}: R1b hold"
        trace.torque.append(p_torque)
        trace.code.append(int(py.code))
        trace.onsets.append(p_onsets)
        trace.cleared.append(p_state["cleared"])
        trace.session.append(p_state["session"])
        trace.held.append(py.held)
    TOTALS["vectors"] += 1
    TOTALS["ticks"] += len(vec.ticks)
    TOTALS["frames"] += nframes
    TOTALS["onsets"] += sum(len(o) for o in trace.onsets)
    return trace


def run_all_bases(lib, cfg, vec: Vector, runs=RUNS) -> Trace:
    traces = [run_both(lib, cfg, vec, *run) for run in runs]
    return traces[0]


# --------------------------------------------------------------------------- senders
class Sim:
    """A MotorCommand sender with its own counter (a simulator, or an attacker that has one)."""

    def __init__(self, cfg, session: int, first_counter: int = 0) -> None:
        self.p = RigProtocol.from_dbc(cfg.files["dbc"], node=NODE_SIMULATOR)
        self.p.session = session
        self.p._tx_counter[self.p.frame_id("MotorCommand")] = first_counter % COUNTER_MODULO
        self.mc = self.p.layout("MotorCommand")
        self.last: can.Message | None = None

    def cmd(self, torque_nm: float, enable: bool = True, pedal_counter: int = 0) -> can.Message:
        self.last = self.p.encode_motor_command(torque_nm, enable, pedal_counter % COUNTER_MODULO)
        return self.last

    def forge(self, torque_nm: float, enable: bool, counter: int, session: int) -> can.Message:
        """A well-formed MotorCommand with a chosen counter (valid checksum)."""
        return self.mc.message(self.mc.pack((torque_nm, enable, 0, session), counter % COUNTER_MODULO))


def counter_of(proto: RigProtocol, msg: can.Message) -> int:
    return proto.layout("MotorCommand").unpack(msg.data)[1]


def raw(frame_id: int, data: bytes) -> can.Message:
    """A frame with whatever payload (no checksum fixed up)."""
    return can.Message(arbitration_id=frame_id, data=bytearray(data), is_extended_id=False, dlc=len(data), check=False)


def sealed(frame_id: int, data: bytes | bytearray, **kw) -> can.Message:
    d = bytearray(data[:8])
    d[7] = crc8_frame(frame_id, d)
    return can.Message(arbitration_id=frame_id, data=d, is_extended_id=False, dlc=8, check=False, **kw)


def with_raw(proto: RigProtocol, msg: can.Message, frame: str, signal: str, raw: int) -> can.Message:
    """``msg`` with one signal's raw bits replaced (placed by the layout compiled from the DBC), re-sealed."""
    sig = proto.layout(frame).signal(signal)
    word = int.from_bytes(msg.data, "little")
    word = (word & ~(sig.mask << sig.start)) | ((raw & sig.mask) << sig.start)
    return sealed(msg.arbitration_id, word.to_bytes(8, "little"))


def copy(msg: can.Message, **changes) -> can.Message:
    kw = dict(
        arbitration_id=msg.arbitration_id,
        data=bytearray(msg.data),
        is_extended_id=msg.is_extended_id,
        dlc=msg.dlc,
        check=False,
    )
    kw.update(changes)
    return can.Message(**kw)


GENUINE_AT = 0.3  # the genuine MotorCommand arrives 0.3 ms into each tick
SESSION_A, SESSION_B = 0x4A11, 0xB0B0


def genuine_stream(
    cfg, vec: Vector, ticks: range, sim: Sim, torque=lambda k: 60.0, enable=lambda k: True, extra=lambda k: ()
) -> None:
    for k in ticks:
        vec.add(k, (GENUINE_AT, sim.cmd(torque(k), enable(k), k)), *extra(k))


# --------------------------------------------------------------------------- basic pieces
def test_crc_matches_the_published_check_value_and_python(lib):
    assert lib.bbw_crc8_sae_j1850(b"123456789", 9) == CRC8_CHECK_VALUE == crc8_sae_j1850(b"123456789")
    # hw/README.md worked examples
    assert lib.bbw_crc8_frame(0x010, bytes.fromhex("d204010000000071")) == 0x71
    assert lib.bbw_crc8_frame(0x011, bytes.fromhex("04a6006908190577")) == 0x77
    assert lib.bbw_crc8_frame(0x010, bytes.fromhex("000000000000017f")) == 0x7F
    rng = random.Random(8)
    for _ in range(3000):
        fid = rng.randrange(0x800)
        data = bytes(rng.randrange(256) for _ in range(8))
        assert lib.bbw_crc8_frame(fid, data) == crc8_frame(fid, data)
        buf = bytes(rng.randrange(256) for _ in range(rng.randrange(20)))
        assert lib.bbw_crc8_sae_j1850(buf, len(buf)) == crc8_sae_j1850(buf)


def test_counter_rule_and_constants_match_python(lib, cfg):
    for last in range(COUNTER_MODULO):
        for c in range(COUNTER_MODULO):
            assert lib.bbw_counter_accepts(last, c) == (1 <= (c - last) % COUNTER_MODULO <= MAX_COUNTER_STEP)
    out = (ctypes.c_double * len(CONSTANT_NAMES))()
    lib.shim_constants(out)
    c = dict(zip(CONSTANT_NAMES, out))
    proto = load_protocol(cfg, node=NODE_RIG)
    want = dict(
        RATE_WINDOW_PERIODS=RATE_WINDOW_PERIODS,
        RATE_SLACK_FRAMES=RATE_SLACK_FRAMES,
        BAD_FRAME_REJECTS=BAD_FRAME_REJECTS,
        BAD_FRAME_WINDOW_S=BAD_FRAME_WINDOW_S,
        TORQUE_LIMIT_NM=cfg.plant.torque_limit_nm,
        PULL_LIMIT_NM=cfg.plant.pull_limit_nm,
        MAX_SLEW_NM_PER_S=cfg.plant.max_slew_nm_per_s,
        WATCHDOG_S=cfg.plant.watchdog_s,
        DT_S=proto.period_s("MotorCommand"),
        DBC_VERSION=proto.version,
        COUNTER_MODULO=COUNTER_MODULO,
        MAX_COUNTER_STEP=MAX_COUNTER_STEP,
        CRC8_POLY=CRC8_POLY,
        CRC8_INIT=CRC8_INIT,
        CRC8_XOR_OUT=CRC8_XOR_OUT,
        CRC8_CHECK_VALUE=CRC8_CHECK_VALUE,
        NONE=FaultCode.NONE,
        WATCHDOG=FaultCode.WATCHDOG,
        BAD_FRAME=FaultCode.BAD_FRAME,
        OVER_TORQUE=FaultCode.OVER_TORQUE,
        SECOND_SENDER=FaultCode.SECOND_SENDER,
        MAX_ONSETS=MAX_ONSETS,
    )
    assert {k: c[k] for k in want} == {k: float(v) for k, v in want.items()}
    assert cfg.dt == proto.period_s("MotorCommand")
    receives = proto.receiver().frame_ids
    assert [i for i in range(0x800) if lib.bbw_rig_guard_receives(i)] == sorted(receives)


# --------------------------------------------------------------------------- vectors
def test_genuine_1khz_stream(lib, cfg):
    sim = Sim(cfg, SESSION_A)
    vec = Vector("genuine")

    def extra(k):  # the simulator's other frames the rig receives: SimFault (none active) and VisualCue
        out = []
        if k % 50 == 0:
            out.append((0.6, sim.p.encode_visual_cue(0.01 + 1e-4 * k, 27.8, TrialPhase.FOLLOWING)))
        if k % 100 == 0:
            out.append((0.7, sim.p.encode_fault(FaultCode.NONE, False)))
        return out

    genuine_stream(
        cfg,
        vec,
        range(1, 3001),
        sim,
        torque=lambda k: 60.0 + 50.0 * math.sin(2 * math.pi * k / 500),
        enable=lambda k: k > 5,
        extra=extra,
    )
    tr = run_all_bases(lib, cfg, vec)
    assert tr.codes() == [] and tr.session[-1] == SESSION_A
    assert abs(tr.torque[-1] - (60.0 + 50.0 * math.sin(2 * math.pi * 3000 / 500))) < 0.01


@pytest.mark.parametrize("same_session", [True, False])
def test_foreign_sender_with_its_own_counter(lib, cfg, same_session):
    sim = Sim(cfg, SESSION_A)
    bad = Sim(cfg, SESSION_A if same_session else SESSION_B, first_counter=9)
    vec = Vector(f"foreign sender (same session: {same_session})")
    genuine_stream(
        cfg,
        vec,
        range(1, 501),
        sim,
        torque=lambda k: 40.0,
        extra=lambda k: [(0.8, bad.cmd(-150.0 if k % 2 else 100.0))] if k > 200 else [],
    )
    tr = run_all_bases(lib, cfg, vec)
    assert FaultCode.SECOND_SENDER in tr.codes()
    assert all(t == 0.0 for t in tr.torque[215:])  # latched within a few ms, never re-armed


def test_counter_hijack(lib, cfg):
    sim = Sim(cfg, SESSION_A)
    bad = Sim(cfg, SESSION_A)
    vec = Vector("counter hijack")
    for k in range(1, 401):
        g = sim.cmd(30.0, True, k)
        frames = [(GENUINE_AT, g)]
        if k > 100:  # right after each genuine frame: the same session, the counter + 1
            frames.append(
                (GENUINE_AT + 0.01, bad.forge(-2.0 if k % 2 else 100.0, True, counter_of(sim.p, g) + 1, SESSION_A))
            )
        vec.add(k, *frames)
    tr = run_all_bases(lib, cfg, vec)
    # tick 101 (index 100) carries the first forged frame; the next genuine frame is stale
    assert tr.onsets[101] == [(FaultCode.SECOND_SENDER, 0x10)]
    assert all(t == 0.0 for t in tr.torque[101:])
    assert tr.held[100] and tr.torque[100] == tr.torque[99] == 30.0  # R1b: the forged one never applied


@pytest.mark.parametrize("valid_crc", [False, True])
def test_random_payload_flood_at_5khz(lib, cfg, valid_crc):
    sim = Sim(cfg, SESSION_A)
    rng = random.Random(5000 + valid_crc)
    vec = Vector(f"5 kHz flood (valid checksum: {valid_crc})")

    def flood(k):
        if not 100 < k <= 700:
            return []
        out = []
        for j in range(5):
            data = bytes(rng.randrange(256) for _ in range(8))
            msg = sealed(0x10, data) if valid_crc else raw(0x10, data)
            out.append(((j + 0.5) / 5.0, msg))
        return out

    genuine_stream(cfg, vec, range(1, 801), sim, torque=lambda k: 20.0, extra=flood)
    tr = run_all_bases(lib, cfg, vec)
    assert set(tr.codes()) & {FaultCode.SECOND_SENDER, FaultCode.BAD_FRAME}
    assert all(t == 0.0 for t in tr.torque[102:701])


def test_another_session_then_a_silence_hands_the_rig_over(lib, cfg):
    a, b = Sim(cfg, SESSION_A), Sim(cfg, SESSION_B, first_counter=3)
    vec = Vector("second session")
    for k in range(1, 1201):
        frames = []
        if k <= 600:
            frames.append((GENUINE_AT, a.cmd(50.0, True, k)))
        if k > 300:  # a second simulator starts on the same bus; from k=601 it is alone
            enable = not (650 <= k < 652)  # its re-arm handshake once it has the rig
            frames.append((0.7, b.cmd(25.0, enable, k)))
        vec.add(k, *frames)
    tr = run_all_bases(lib, cfg, vec)
    assert tr.onsets[300] == [(FaultCode.SECOND_SENDER, 0x10)]
    assert FaultCode.WATCHDOG in tr.codes() and tr.session[-1] == SESSION_B
    assert tr.torque[-1] == 25.0


def test_over_torque_push_and_pull(lib, cfg):
    sim = Sim(cfg, SESSION_A)
    push, pull = cfg.plant.torque_limit_nm, cfg.plant.pull_limit_nm
    plan = (
        [(push, True)] * 20
        + [(push + 0.01, True)] * 5
        + [(0.0, False)] * 2
        + [(10.0, True)] * 10
        + [(-pull, True)] * 10
        + [(-pull - 0.01, True)] * 3
        + [(-pull, False)] * 2
        + [(-pull, True)] * 5
        + [(200.0, True)] * 3
        + [(200.0, False)] * 3
        + [(0.0, True)] * 3
        + [(-200.0, True)] * 3
        + [(-200.0, False)] * 2
        + [(-200.0, True)] * 2
        + [(-1.0, False)] * 1
        + [(-1.0, True)] * 10
    )
    vec = Vector("over-torque")
    genuine_stream(
        cfg, vec, range(1, len(plan) + 1), sim, torque=lambda k: plan[k - 1][0], enable=lambda k: plan[k - 1][1]
    )
    tr = run_all_bases(lib, cfg, vec)
    over = [o for tick in tr.onsets for o in tick if o[0] == FaultCode.OVER_TORQUE]
    # detail: |torque| in whole N*m (guard.py); -200 after enable=0 re-arms and trips again at once
    assert [d for _, d in over] == [150, 2, 200, 200, 200]
    assert max(tr.torque) == push and min(tr.torque) == -pull


def test_silence_beyond_the_watchdog_then_the_re_arm_handshake(lib, cfg):
    sim = Sim(cfg, SESSION_A)
    vec = Vector("watchdog and re-arm")
    k = 0

    def send(n, torque=80.0, enable=True):
        nonlocal k
        for _ in range(n):
            k += 1
            vec.add(k, (GENUINE_AT, sim.cmd(torque, enable, k)))

    def silence(n):
        nonlocal k
        for _ in range(n):
            k += 1
            vec.add(k)

    send(50)
    for gap in (1, 2, 3, 4, 5, 6, 7, 10, 50, 400):  # 5 silent ticks: the command is exactly 5 ms old
        silence(gap)
        send(20)  # enable=1 again: a latched rig stays off ...
        send(2, enable=False)  # ... until enable=0 ...
        send(30)  # ... then enable=1
    k += 70_000  # a silence of 70 s: the watchdog detail saturates
    silence(1)
    send(5, enable=False)
    send(20)
    tr = run_all_bases(lib, cfg, vec)
    details = [d for tick in tr.onsets for c, d in tick if c == FaultCode.WATCHDOG]
    assert len(details) >= 6 and details[-1] == 0xFFFF and tr.torque[-1] == 80.0


def test_slew_ramps(lib, cfg):
    sim = Sim(cfg, SESSION_A)
    steps = [150.0, -2.5, 150.0, 0.01, 0.0, 120.0, -2.0, 75.5, 75.49, 0.3, 149.99]
    plan = []
    for s in steps:
        plan += [(s, True)] * 12
    plan += [(100.0, True)] * 3 + [(100.0, False)] + [(100.0, True)] * 12  # enable=0 mid-ramp: off at once
    vec = Vector("slew")
    genuine_stream(
        cfg, vec, range(1, len(plan) + 1), sim, torque=lambda k: plan[k - 1][0], enable=lambda k: plan[k - 1][1]
    )
    tr = run_all_bases(lib, cfg, vec)
    step = cfg.plant.max_slew_nm_per_s * cfg.dt
    assert tr.codes() == []
    assert max(abs(b - a) for a, b in zip(tr.torque, tr.torque[1:]) if a != 0.0 and b != 0.0) <= step + 1e-9


def test_dbc_range_boundaries_and_malformed_frames(lib, cfg):
    """Each received signal at its DBC raw limits and one beyond, with a valid checksum; bad formats."""
    sim = Sim(cfg, SESSION_A)
    proto = sim.p
    raws = {
        ("MotorCommand", "torque_nm"): (-20001, -20000, 20000, 20001, -32768, 32767),
        ("MotorCommand", "session"): (0, 1, 65535),
        ("SimFault", "code"): (12, 13, 255),
        ("SimFault", "active"): (0, 1),
        ("VisualCue", "visual_angle_rad"): (3141600, 3141601, 0xFFFFFF),
        ("VisualCue", "speed_m_s"): (10000, 10001, 65535),
        ("VisualCue", "phase"): (8, 9, 255),
    }
    for (frame, sig), values in raws.items():  # the limits the test uses are the DBC's
        lay = proto.layout(frame).signal(sig)
        assert lay.raw_min in values or lay.raw_max in values
    vec = Vector("range boundaries")
    k = 0
    for (frame, sig), values in raws.items():
        for raw in values:
            k += 1
            base = {
                "MotorCommand": lambda: sim.cmd(10.0, True, k),
                "SimFault": lambda: proto.encode_fault(FaultCode.NONE, False, 7),
                "VisualCue": lambda: proto.encode_visual_cue(0.5, 20.0, TrialPhase.BRAKING),
            }[frame]()
            frames = [(0.5, with_raw(proto, base, frame, sig, raw))]
            if frame != "MotorCommand":
                frames.append((GENUINE_AT, sim.cmd(10.0, True, k)))
            vec.add(k, *frames)
    good = sim.cmd(10.0)
    odd = [
        copy(good, is_extended_id=True),
        copy(good, is_remote_frame=True, data=bytearray()),
        copy(good, is_error_frame=True),
        copy(good, is_fd=True, data=bytearray(good.data) + bytes(4), dlc=12),
        copy(good, dlc=7),
        copy(good, data=bytearray(good.data[:7]), dlc=7),
        copy(good, arbitration_id=0x11),
        copy(good, arbitration_id=0x7FF),
        copy(good, arbitration_id=0x30),
        copy(good, arbitration_id=0x20),
    ]
    for msg in odd:
        k += 1
        vec.add(k, (GENUINE_AT, sim.cmd(10.0, True, k)), (0.9, msg))
    tr = run_all_bases(lib, cfg, vec)
    assert FaultCode.BAD_FRAME in tr.codes()


def test_rig_side_faults_latch_until_the_handshake(lib, cfg):
    sim = Sim(cfg, SESSION_A)
    plan = [(60.0, True)] * 30 + [(60.0, True)] * 20 + [(0.0, False)] * 2 + [(60.0, True)] * 20
    vec = Vector(
        "rig-side faults",
        trips={20: FaultCode.OVER_TEMPERATURE, 25: FaultCode.ESTOP, 26: FaultCode.ESTOP, 51: FaultCode.OVER_TRAVEL},
    )
    genuine_stream(
        cfg, vec, range(1, len(plan) + 1), sim, torque=lambda k: plan[k - 1][0], enable=lambda k: plan[k - 1][1]
    )
    # a fault latched by the firmware in the very tick in which enable=0 and enable=1 both arrive
    # holds torque off for that tick; the latch is released in the next one
    k = len(plan)
    vec.trips[k + 5] = FaultCode.BUS_ERROR
    for j in range(1, 11):
        frames = [(GENUINE_AT, sim.cmd(60.0, True, k + j))]
        if j == 5:
            frames = [(0.2, sim.cmd(0.0, False, k + j)), (0.4, sim.cmd(60.0, True, k + j))]
        vec.add(k + j, *frames)
    tr = run_all_bases(lib, cfg, vec)
    assert tr.codes() == [FaultCode.OVER_TEMPERATURE, FaultCode.ESTOP, FaultCode.OVER_TRAVEL, FaultCode.BUS_ERROR]
    assert tr.torque[k + 4] == 0.0 and tr.cleared[k + 5] == [FaultCode.BUS_ERROR] and tr.torque[k + 5] > 0.0


def test_a_watchdog_never_hides_the_cause_of_a_latch(lib, cfg):
    """Over-temperature latched, then commands stop (the watchdog fires too): the reported code stays
    over_temperature, so the simulator does not re-arm it by itself (hw/README.md, simulator rule 6)."""
    sim = Sim(cfg, SESSION_A)
    vec = Vector("watchdog on top of a latch", trips={20: FaultCode.OVER_TEMPERATURE})
    genuine_stream(cfg, vec, range(1, 40), sim, torque=lambda k: 60.0)
    for k in range(40, 50):
        vec.add(k)  # silence: the watchdog fires
    genuine_stream(cfg, vec, range(50, 80), sim, torque=lambda k: 60.0)
    tr = run_all_bases(lib, cfg, vec)
    assert FaultCode.WATCHDOG in tr.codes()
    assert tr.code[-1] == FaultCode.OVER_TEMPERATURE and tr.torque[-1] == 0.0


def test_commands_lost_in_a_full_socket_are_no_second_sender(lib, cfg):
    """The rig's loop is late and its socket drops 8..15 commands: the next one read carries a
    counter that looks old, but by the bus's clock it came 9+ ms later, so the counter starts anew
    (R1); a command just 1 ms after the last accepted one with an old counter is a second sender."""
    sim = Sim(cfg, SESSION_A)
    vec = Vector("lost commands")
    k = 0
    for lost in (8, 10, 15):
        for _ in range(30):
            k += 1
            vec.add(k, (GENUINE_AT, sim.cmd(60.0, True)))
        for _ in range(lost):
            sim.cmd(60.0, True)  # sent, dropped by the rig's full socket
        late = sim.cmd(60.0, True)
        vec.stamps[id(late)] = (k + lost + GENUINE_AT) * cfg.dt  # its receive time: lost+1 periods on
        k += 1
        vec.add(k, (GENUINE_AT, late))  # read in the next tick (the rig's loop was late)
    tr = run_all_bases(lib, cfg, vec)
    assert FaultCode.SECOND_SENDER not in tr.codes() and tr.torque[-1] == 60.0


def test_window_boundaries(lib, cfg):
    """The rules' windows at their exact edges (exact in binary only near time zero):
    RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES + 1 MotorCommands spanning exactly RATE_WINDOW_PERIODS
    periods (a second source) or a little more (not), and BAD_FRAME_REJECTS rejections exactly
    BAD_FRAME_WINDOW_S apart (bad_frame) or a tick more (not)."""
    dt = cfg.dt
    window = RATE_WINDOW_PERIODS * dt
    n = RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES + 1
    edge = round(BAD_FRAME_WINDOW_S / dt)
    assert (0.0 + window) - 0.0 == window and edge * dt - 0.0 == BAD_FRAME_WINDOW_S
    sim = Sim(cfg, SESSION_A)
    vec = Vector("window edges")
    sf = sim.p.encode_fault(FaultCode.NONE, False)
    broken = bytearray(sf.data[:7]) + bytes([sf.data[7] ^ 1])  # a SimFault with a bad checksum

    def piece(k0, span, rejected_at):
        for j in range(300):
            k = k0 + j
            frames = []
            if j < n:  # the burst: n MotorCommands stamped outright, first at k0*dt, last at k0*dt + span
                m = sim.cmd(20.0, True, k)
                vec.stamps[id(m)] = k0 * dt + (span * j / (n - 1) if j < n - 1 else span)
                frames.append((GENUINE_AT, m))
            elif j >= n + 12:  # after a silence of 12 ms: 1 kHz, re-arming now and then
                frames.append((GENUINE_AT, sim.cmd(20.0, j % 40 != 0, k)))
            if j in rejected_at:
                frames.append((0.5, copy(sf, data=bytearray(broken))))
            vec.add(k, *frames)

    piece(0, window, (0, edge // 2, edge))  # exactly at the edges: second_sender, bad_frame
    piece(1000, window * 1.0001, (20, 20 + edge // 2, 21 + edge))  # just beyond them: neither
    tr = run_both(lib, cfg, vec)  # the zero time base, where the edges are exact
    run_both(lib, cfg, vec, *BASES[1])
    assert tr.onsets[n - 1] == [(FaultCode.SECOND_SENDER, 0x10)] and tr.onsets[edge] == [(FaultCode.BAD_FRAME, 0x20)]
    assert tr.codes().count(FaultCode.SECOND_SENDER) == 1 and tr.codes().count(FaultCode.BAD_FRAME) == 1


def test_re_arm_does_not_depend_on_the_caller_taking_events(lib, cfg):
    """R6 asks whether a fault was raised in this tick (a per-tick flag), not whether events are
    waiting: a Python caller that never calls take_events() re-arms after the handshake as the C
    does.  A rig-side fault latched in the very tick of the handshake still holds it off a tick."""
    traces = []
    for take in (True, False):
        sim = Sim(cfg, SESSION_A)
        vec = Vector(f"re-arm, events taken: {take}", take_events=take)
        k = 0

        def send(n, torque=60.0, enable=True):
            nonlocal k
            for _ in range(n):
                k += 1
                vec.add(k, (GENUINE_AT, sim.cmd(torque, enable, k)))

        send(50)
        k += 8  # a silence longer than the watchdog
        vec.add(k)
        send(10)
        send(2, enable=False)
        send(30)  # re-armed
        vec.trips[k + 1] = FaultCode.ESTOP
        send(10)
        send(2, enable=False)
        send(30)  # re-armed
        vec.trips[k + 2] = FaultCode.OVER_TEMPERATURE  # in the tick in which enable=0 and enable=1 arrive
        send(1)
        k += 1
        vec.add(k, (0.2, sim.cmd(0.0, False, k)), (0.4, sim.cmd(60.0, True, k)))
        send(30)
        traces.append(run_all_bases(lib, cfg, vec))
    taken, kept = traces
    assert kept.onsets == taken.onsets and kept.cleared == taken.cleared and kept.torque == taken.torque
    assert [c for tick in kept.cleared for c in tick] == [
        FaultCode.WATCHDOG,
        FaultCode.ESTOP,
        FaultCode.OVER_TEMPERATURE,
    ]
    i = next(i for i, c in enumerate(kept.cleared) if c == [FaultCode.OVER_TEMPERATURE])
    assert kept.torque[i - 1] == 0.0 and kept.code[i - 1] == FaultCode.OVER_TEMPERATURE  # held a tick
    assert kept.torque[-1] == 60.0


def test_a_latched_flood_announces_each_code_once_per_latch(lib, cfg):
    """A 5 kHz flood raises second_sender and bad_frame every tick; while latched, a code already
    raised in this latch is no new onset (no RigFault storm), the latched code is the newest, and
    after the re-arm (by a new session, after a silence: R6) the same codes are announced again."""
    sim = Sim(cfg, SESSION_A)
    rng = random.Random(2000)
    vec = Vector(
        "no fault-frame storm",
        trips={200: FaultCode.OVER_TEMPERATURE, 250: FaultCode.OVER_TEMPERATURE, 300: FaultCode.ESTOP},
    )

    def flood(k):
        if not (100 < k <= 400 or 500 < k <= 520):
            return []
        return [((j + 0.5) / 5.0, raw(0x10, bytes(rng.randrange(256) for _ in range(8)))) for j in range(5)]

    # R6: the session locked at the second_sender never releases it: after the flood a silence (the
    # watchdog unlocks it), then a simulator started anew with its own session does the handshake
    genuine_stream(cfg, vec, range(1, 421), sim, torque=lambda k: 40.0, extra=flood)
    for k in range(421, 441):
        vec.add(k)
    genuine_stream(
        cfg,
        vec,
        range(441, 601),
        Sim(cfg, SESSION_B),
        torque=lambda k: 40.0,
        enable=lambda k: not 450 <= k < 452,
        extra=flood,
    )
    tr = run_all_bases(lib, cfg, vec)
    ss, bf = FaultCode.SECOND_SENDER, FaultCode.BAD_FRAME
    assert tr.onsets[100] == [(ss, 0x10), (bf, 0x10)]
    latch = [c for o in tr.onsets[100:451] for c, _ in o]  # before: 2 onsets every tick of the flood
    assert len(latch) == len(set(latch)) <= 5  # each code once (a watchdog, when the flood starves it)
    assert [c for c, _ in tr.onsets[199] + tr.onsets[299]] == [FaultCode.OVER_TEMPERATURE, FaultCode.ESTOP]
    assert tr.onsets[249] == []  # OVER_TEMPERATURE again, in the same latch
    assert all(
        c == bf for o, c in zip(tr.onsets[100:400], tr.code[100:400]) if FaultCode.WATCHDOG not in [x for x, _ in o]
    )  # the latched code is the newest
    assert tr.cleared[451] == [ss] and tr.torque[460] == 40.0  # re-armed after the flood
    assert tr.onsets[500] == [(ss, 0x10), (bf, 0x10)]  # a new latch: announced again
    assert [c for o in tr.onsets[451:] for c, _ in o] == [ss, bf]


def test_a_clock_stepping_back_is_no_second_sender_or_bad_frame(lib, cfg):
    """A receive timestamp earlier than the previous one restarts the R2 rate window from that
    frame (an NTP step of the bus clock is not a second sender); a now earlier than an ID's last
    rejection restarts its R3 window.  Frames standing still at one timestamp are still counted
    (bounded buffers, identical answers)."""
    dt = cfg.dt
    sim = Sim(cfg, SESSION_A)
    vec = Vector("bus clock steps back")
    for k in range(1, 601):
        m = sim.cmd(30.0, True, k)
        ts = (k - 1 + GENUINE_AT) * dt
        if k > 200:
            ts -= 0.5  # NTP steps the bus clock back by 0.5 s ...
        if k > 300:
            ts -= 1.5 * dt  # ... and then by 1.5 ms: the frame is 0.5 ms earlier than the one before
        if k > 400:
            ts -= 1e-6 * (k - 400)  # ... and then it runs slow, by a microsecond a tick
        vec.stamps[id(m)] = ts
        vec.clock_back[k] = (k - 1 + GENUINE_AT) * dt - ts  # the plant resamples its stamp offset
        vec.add(k, (GENUINE_AT, m))
    tr = run_all_bases(lib, cfg, vec)
    assert tr.codes() == [] and tr.torque[-1] == 30.0

    # the tick clock steps back too, between rejections of one ID (SimFault with a bad checksum)
    sim = Sim(cfg, SESSION_A)
    sf = sim.p.encode_fault(FaultCode.NONE, False)
    broken = bytearray(sf.data[:7]) + bytes([sf.data[7] ^ 1])
    vec = Vector("tick clock steps back")
    ks = list(range(2001, 2101)) + list(range(1001, 1201))  # 1 s back after tick 2100
    for k in ks:
        frames = [(GENUINE_AT, sim.cmd(30.0, True, k))]
        if k in (2080, 2100, 1001, 1140, 1150, 1160):
            frames.append((0.5, copy(sf, data=bytearray(broken))))
        vec.add(k, *frames)
    tr = run_all_bases(lib, cfg, vec)
    after = ks.index(1160)
    assert tr.codes() == [FaultCode.BAD_FRAME] and tr.onsets[after] == [(FaultCode.BAD_FRAME, 0x20)]

    # a burst of frames all stamped alike (a frozen bus clock): counted, bounded, a second source
    sim = Sim(cfg, SESSION_A)
    vec = Vector("timestamps standing still")
    for k in range(1, 61):
        frames = [(GENUINE_AT, sim.cmd(30.0, True, k))]
        if k == 30:
            frames = [(GENUINE_AT, sim.cmd(30.0, True, k)) for _ in range(RATE_WINDOW_PERIODS + RATE_SLACK_FRAMES)]
        for _, m in frames:
            vec.stamps[id(m)] = 0.0123 if 20 <= k <= 30 else (k - 1 + GENUINE_AT) * dt
        vec.clock_back[k] = (k - 1 + GENUINE_AT) * dt - vec.stamps[id(frames[0][1])]  # resampled offset
        vec.add(k, *frames)
    tr = run_all_bases(lib, cfg, vec)
    assert tr.codes() == [FaultCode.SECOND_SENDER] and tr.onsets[29] == [(FaultCode.SECOND_SENDER, 0x10)]


def test_29_bit_frames_with_the_motor_command_number_are_not_counted(lib, cfg):
    """Only 11-bit MotorCommand frames count toward the R2 rate: a 29-bit frame with the number
    0x010 is another frame, ignored by the validator.  The same burst on the 11-bit ID is a second
    source."""
    sim = Sim(cfg, SESSION_A)
    rng = random.Random(29)
    vec = Vector("29-bit frames on 0x010")

    def extra(k):
        if 100 < k <= 200:  # 5 kHz of extended frames: copies of the genuine one and random payloads
            g = sim.last
            return [
                (
                    (j + 0.5) / 5.0,
                    copy(g, is_extended_id=True)
                    if j % 2
                    else copy(sealed(0x10, bytes(rng.randrange(256) for _ in range(8))), is_extended_id=True),
                )
                for j in range(5)
            ]
        if 250 < k <= 252:
            return [((j + 0.5) / 5.0, sealed(0x10, bytes(rng.randrange(256) for _ in range(8)))) for j in range(5)]
        return []

    genuine_stream(cfg, vec, range(1, 301), sim, torque=lambda k: 70.0, extra=extra)
    tr = run_all_bases(lib, cfg, vec)
    assert all(o == [] for o in tr.onsets[:250]) and tr.torque[249] == 70.0
    assert FaultCode.SECOND_SENDER in tr.codes()


def test_a_zero_command_drops_the_torque_at_once(lib, cfg):
    """R7 slews toward an in-limit command, except that a command of exactly 0 N*m drops the torque
    to zero at once (the safe direction); 0.01 N*m is slewed like any other."""
    sim = Sim(cfg, SESSION_A)
    plan = [150.0] * 10 + [0.0] * 3 + [150.0] * 10 + [0.01] * 10 + [-2.5] * 3 + [0.0] * 2 + [-2.5] * 2
    vec = Vector("zero at once")
    genuine_stream(cfg, vec, range(1, len(plan) + 1), sim, torque=lambda k: plan[k - 1])
    tr = run_all_bases(lib, cfg, vec)
    step = cfg.plant.max_slew_nm_per_s * cfg.dt
    assert tr.codes() == []
    assert tr.torque[9] == 150.0 and tr.torque[10] == 0.0  # 150 -> 0 in one tick
    assert tr.torque[22] == 150.0 and tr.torque[23] == pytest.approx(150.0 - step)  # toward 0.01: slewed
    assert tr.torque[35] == -2.5 and tr.torque[36] == 0.0  # -2.5 -> 0 in one tick


# --------------------------------------------------------------------------- the seeded random mix
def random_mix(cfg, seed: int, n_ticks: int) -> Vector:
    rng = random.Random(seed)
    a = Sim(cfg, rng.randrange(1, 0x10000))
    proto = a.p
    vec = Vector(f"random mix seed {seed}")
    torque, enable_hold, attack, attack_left = 50.0, 0, None, 0
    foreign = Sim(cfg, a.p.session, first_counter=rng.randrange(16))  # sniffed the session, own counter
    other = Sim(cfg, rng.randrange(1, 0x10000), first_counter=rng.randrange(16))  # another simulator
    k = 0
    while len(vec.ticks) < n_ticks:
        r = rng.random()
        k += 1 if r < 0.985 else (rng.randint(2, 12) if r < 0.9995 else rng.randint(100, 80_000))
        if r >= 0.9995 and rng.random() < 0.5:  # after the long silence, a simulator started anew (R6:
            a = Sim(cfg, rng.randrange(1, 0x10000))  # only another session releases a second_sender latch)
            proto = a.p
            foreign = Sim(cfg, a.p.session, first_counter=rng.randrange(16))
        frames: list[tuple[float, can.Message]] = []
        # the genuine simulator: a random walk, sometimes beyond the limits, sometimes a handshake
        if rng.random() < 0.006:
            torque = rng.choice([150.0, 150.01, -2.5, -2.51, 0.0, 0.01, -200.0, 200.0, rng.uniform(-5, 160)])
        else:  # mean-reverting toward 60 N*m, with slew-limited jumps now and then
            jump = rng.choice([-80.0, 80.0]) if rng.random() < 0.01 else 0.0
            torque = min(200.0, max(-200.0, torque + 0.05 * (60.0 - torque) + rng.gauss(0, 3.0) + jump))
        if enable_hold == 0 and rng.random() < 0.03:
            enable_hold = rng.randint(1, 3)
        enable = enable_hold == 0
        enable_hold = max(0, enable_hold - 1)
        if rng.random() < 0.95:
            g = a.cmd(torque, enable, k)
            frames.append((rng.uniform(0.05, 0.6), g))
            x = rng.random()
            if x < 0.003:
                frames.append((0.65, copy(g)))  # a repeat: stale
            elif x < 0.007:
                bad = bytearray(g.data)
                bad[rng.randrange(8)] ^= 1 << rng.randrange(8)
                frames.append((0.66, copy(g, data=bad)))  # a corrupted copy
            elif x < 0.01:
                frames.append(
                    (
                        0.67,
                        rng.choice(
                            [
                                copy(g, is_extended_id=True),
                                copy(g, dlc=rng.randrange(9)),
                                copy(g, is_remote_frame=True),
                                copy(g, is_error_frame=True),
                                copy(g, is_fd=True),
                                copy(g, data=bytearray(g.data[:6])),
                            ]
                        ),
                    )
                )
        # the simulator's other frames, sometimes corrupted or out of range
        if k % 50 == 0 or rng.random() < 0.005:
            vc = proto.encode_visual_cue(rng.uniform(0, 3.14), rng.uniform(0, 100), rng.randrange(9))
            if rng.random() < 0.1:
                vc = with_raw(proto, vc, "VisualCue", "phase", rng.randrange(9, 256))
            frames.append((0.7, vc))
        if k % 100 == 0 or rng.random() < 0.003:
            sf = proto.encode_fault(rng.randrange(13), rng.random() < 0.5, rng.randrange(65536))
            if rng.random() < 0.1:
                sf = copy(sf, data=bytearray(sf.data[:7]) + bytes([sf.data[7] ^ 0x5A]))
            frames.append((0.75, sf))
        if rng.random() < 0.01:  # unrelated traffic
            frames.append(
                (
                    rng.uniform(0, 1),
                    sealed(
                        rng.choice([0x11, 0x12, 0x21, 0x40, 0x7FF, rng.randrange(0x800)]),
                        bytes(rng.randrange(256) for _ in range(8)),
                    ),
                )
            )
        # attacks come and go
        if attack is None and rng.random() < 0.002:
            attack = rng.choice(["foreign", "other session", "hijack", "flood", "valid crc flood", "slow other"])
            attack_left = rng.randint(3, 150)
        if attack is not None:
            if attack == "foreign":
                frames.append((0.8, foreign.cmd(rng.uniform(-3, 150), True)))
            elif attack == "other session":
                frames.append((0.8, other.cmd(rng.uniform(-3, 150), rng.random() < 0.8)))
            elif attack == "slow other":
                if rng.random() < 0.1:
                    frames.append((0.8, other.cmd(10.0, True)))
            elif attack == "hijack" and a.last is not None:
                frames.append((0.61, foreign.forge(-2.0, True, counter_of(a.p, a.last) + 1, a.p.session)))
            else:
                for j in range(rng.randint(1, 5)):
                    data = bytes(rng.randrange(256) for _ in range(8))
                    frames.append(
                        ((j + 0.5) / 5, sealed(0x10, data) if attack == "valid crc flood" else raw(0x10, data))
                    )
            attack_left -= 1
            if attack_left <= 0:
                attack = None
        if rng.random() < 0.001:
            vec.trips[k] = rng.choice([FaultCode.ESTOP, FaultCode.OVER_TEMPERATURE, FaultCode.BUS_ERROR])
        vec.add(k, *frames)
    return vec


@pytest.mark.parametrize("seed", range(8))
def test_seeded_random_mix(lib, cfg, seed):
    vec = random_mix(cfg, seed, 4000)
    tr = run_all_bases(lib, cfg, vec)
    assert any(t != 0.0 for t in tr.torque)  # the mix does apply torque between its faults


# --------------------------------------------------------------------------- R1b, the exit burst, own IDs, R4
@pytest.mark.parametrize("forged_first", [False, True])
def test_a_forged_command_in_the_genuine_ones_tick_is_never_applied(lib, cfg, forged_first):
    """R1b: with the sniffed session and the next counter, after (or before) the genuine command in
    one tick: held (or latched at once), never applied."""
    sim = Sim(cfg, SESSION_A)
    bad = Sim(cfg, SESSION_A)
    vec = Vector(f"forged in the genuine tick (first: {forged_first})")
    for k in range(1, 61):
        g = sim.cmd(4.32, True, k)
        frames = [(GENUINE_AT, g)]
        if k == 40:
            c = counter_of(sim.p, g) + (0 if forged_first else 1)
            frames.append((GENUINE_AT + (-0.1 if forged_first else 0.1), bad.forge(150.0, True, c, SESSION_A)))
        vec.add(k, *frames)
    tr = run_all_bases(lib, cfg, vec)
    assert max(tr.torque) == tr.torque[38] == 4.32
    assert tr.torque[39] == (0.0 if forged_first else 4.32) and all(t == 0.0 for t in tr.torque[40:])
    assert tr.codes() == [FaultCode.SECOND_SENDER]


def test_commands_queued_by_a_stall_of_the_rig_are_held(lib, cfg):
    """R1b: a rig that did not run for a few ticks reads the queued commands in one tick (stamps one
    period apart, consecutive counters): held, no fault; then the next single command is applied."""
    sim = Sim(cfg, SESSION_A)
    vec = Vector("rig stall")
    for k in range(1, 101):
        if 50 <= k < 53:
            continue  # the rig does not run; the commands of ticks 50..53 wait in its socket
        if k == 53:
            frames = [(GENUINE_AT + 0.01 * j, sim.cmd(10.0 + kk, True, kk)) for j, kk in enumerate(range(50, 54))]
            for (_, m), kk in zip(frames, range(50, 54)):
                vec.stamps[id(m)] = (kk - 1 + GENUINE_AT) * cfg.dt  # received one period apart
        else:
            frames = [(GENUINE_AT, sim.cmd(10.0 + k, True, k))]
        vec.add(k, *frames)
    tr = run_all_bases(lib, cfg, vec)
    i = [k for k, _ in vec.ticks].index(53)
    assert tr.codes() == [] and tr.held[i] and tr.torque[i] == tr.torque[i - 1]
    assert not tr.held[i + 1] and tr.torque[i + 1] == 10.0 + 54


def test_the_exit_burst_is_no_second_sender(lib, cfg):
    """The simulator's exit after frames at the late edge of their jitter: the tick's command, then
    DISABLE_REPEATS disable frames at once.  Torque zero in that tick (R1b with a disable frame), and
    the disable frames of the locked session with the next counters do not count toward the rate."""
    from bbw_sim.timebase.live.loop import DISABLE_REPEATS

    sim = Sim(cfg, SESSION_A)
    vec = Vector("exit burst")
    for k in range(1, 41):
        frac = 0.95 if k % 2 else 0.05  # bunched: two frames 0.1 ms apart every 2 ms
        vec.add(k, (frac, sim.cmd(30.0, True, k)))
    burst = [(0.96, sim.cmd(30.0, True, 41))] + [
        (0.97 + 0.001 * j, sim.p.disable_frame()) for j in range(DISABLE_REPEATS + RATE_SLACK_FRAMES)
    ]
    vec.add(41, *burst)
    tr = run_all_bases(lib, cfg, vec)
    assert tr.codes() == [] and tr.torque[-1] == 0.0 and tr.torque[-2] == 30.0


def test_frames_on_the_rigs_own_ids_are_a_second_sender(lib, cfg):
    """R2: a standard frame on PedalState, MotorFeedback, RigFault or RigStatus (IDs only the rig sends)
    is a second sender with that ID as detail; a 29-bit frame with the same number is not."""
    rig = load_protocol(cfg, node=NODE_RIG)
    spoofs = [
        rig.encode_pedal_state(0.1, 0.0),
        rig.encode_motor_feedback(0.0, 0, 1),
        rig.encode_fault(FaultCode.NONE, False),
        rig.encode_rig_status(40.0, 0, 0, 150.0),
    ]
    for spoof in spoofs:
        sim = Sim(cfg, SESSION_A)
        vec = Vector(f"own ID 0x{spoof.arbitration_id:03X}")
        for k in range(1, 31):
            extra = []
            if k == 10:
                extra = [(0.5, copy(spoof, is_extended_id=True))]
            if k == 20:
                extra = [(0.5, copy(spoof))]
            vec.add(k, (GENUINE_AT, sim.cmd(20.0, True, k)), *extra)
        tr = run_all_bases(lib, cfg, vec)
        assert tr.onsets[19] == [(FaultCode.SECOND_SENDER, spoof.arbitration_id)] and tr.codes() == [
            FaultCode.SECOND_SENDER
        ], spoof
    assert [i for i in range(0x800) if lib.bbw_rig_guard_sends(i)] == sorted(
        CommandGuard(load_protocol(cfg, node=NODE_RIG), RigLimits.from_plant(cfg.plant), cfg.dt).own_ids
    )


def test_the_watchdog_runs_from_the_receive_time(lib, cfg):
    """R4 from the receive stamp: a command received 0.9 ms before the tick that reads it; the torque is
    zero at the first tick more than watchdog_s after it arrived (with the stamp offset), one tick
    later without it."""
    sim = Sim(cfg, SESSION_A)
    vec = Vector("watchdog from the receive time")
    for k in range(1, 21):
        vec.add(k, (0.1, sim.cmd(10.0, True, k)))
    for k in range(21, 40):
        vec.add(k)
    first_zero = {}
    for now0, ts0, off in RUNS:
        tr = run_both(lib, cfg, vec, now0, ts0, off)
        first_zero[off is None] = next(i for i, t in enumerate(tr.torque) if t == 0.0)
    wd_ticks = round(cfg.plant.watchdog_s / cfg.dt)
    # the last command arrived at 19.1 periods and is read by the tick at 20 (index 19): from its receive
    # time the torque is zero at 25 (index 24: 5.9 ms after it arrived, watchdog_s + less than a period);
    # from the reading tick, at 25 or 26 (age exactly watchdog_s at 25: float rounding decides)
    assert first_zero[False] == 19 + wd_ticks
    assert first_zero[True] in (19 + wd_ticks, 19 + wd_ticks + 1)


def test_report_totals():
    """Print what was compared (pytest -s); runs last in this module."""
    print(
        f"\nC vs Python rig guard: {TOTALS['vectors']} vector runs, {TOTALS['ticks']} ticks, "
        f"{TOTALS['frames']} frames, {TOTALS['onsets']} fault onsets compared"
    )
    if TOTALS["vectors"]:
        assert TOTALS["ticks"] > 0
