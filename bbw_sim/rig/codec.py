"""Frame codec for the pedal rig's CAN protocol, with the layout read from ``hw/pedal_rig.dbc``.

The DBC file is the single source of truth for IDs, bit positions, scaling,
limits, units and enumerations (DESIGN.md, "Codebases worth imitating":
cantools).  Nothing here declares a bit position: at start-up
:meth:`RigProtocol.from_dbc` reads the DBC with cantools and compiles each
message into a :class:`FrameLayout` (start bit, length, signedness, scale,
offset, raw limits) that packs and unpacks with integer shifts.  The compiled
packer is byte-for-byte identical to cantools (``tests/test_rig_codec.py``
checks this with hypothesis) and several times faster, which matters inside
the 1 kHz loop whose whole tick budget is 150 us.

What *is* written in Python are the names: one NamedTuple per frame (the
decoded value) and the two enumerations (:data:`TrialPhase`, which is
:class:`bbw_sim.phases.Phase`, and :class:`FaultCode`).  Loading checks them
against the DBC and refuses a DBC that disagrees, so the two cannot drift
apart silently.

Frame integrity (hw/README.md, "Checksum" and "Counter"):

* byte 7 of every frame is CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, xor-out
  0xFF, not reflected) over the 11-bit frame ID as two bytes (low, high) and
  then data bytes 0..6 (:func:`crc8_frame`);
* every frame has a 4-bit rolling counter, +1 mod 16 per frame and per ID.
  A receiver accepts a counter 1..:data:`MAX_COUNTER_STEP` ahead of the last
  accepted one (a gap means frames were lost; counted, not rejected); the same
  counter (a repeat) or one further ahead (an old frame) is stale and rejected.

Public API::

    proto = RigProtocol.from_dbc(path, node="Simulator")      # RigError on a bad DBC
    msg = proto.encode_motor_command(torque_nm, enable)        # ValueError on NaN / range
    msg = proto.disable_frame()                                # torque 0, enable 0
    msg = proto.encode_pedal_state(stroke_m, force_n=None, rig_ok=True, end_stop=False,
                                   estop_pressed=False, motor_enabled=False, fault=False)
    msg = proto.encode_visual_cue(visual_angle_rad, speed_m_s, phase)
    msg = proto.encode_fault(code, active=True, detail=0)      # SimFault or RigFault by node
    msg = proto.encode_rig_status(motor_temperature_c, can_tx_errors, can_rx_errors,
                                  torque_limit_nm, protocol_version=None)
    rx = proto.receiver()                                      # FrameValidator for this node
    frame = rx.decode(msg)   # PedalState | MotorCommand | Fault | VisualCue | RigStatus | None
    rx.counts                # FrameCounts: accepted, ignored, lost and rejections by reason
    rx.resync()              # after your watchdog fired: accept the next counter, whatever it is

Measured on the build machine (``tests/test_rig_codec.py``, pytest -s): encode
about 2 us (MotorCommand) and 3.5 us (PedalState) including the can.Message;
validate + decode about 2 us (MotorCommand) and 3 us (PedalState); an
unrelated ID costs about 0.1 us.  cantools alone: strict encode about 5-11 us
before counter and checksum, decode 1.4-2.6 us without any checks.

Encoders raise :class:`ValueError` for NaN, infinite or out-of-range values:
the caller must never send such a frame (DESIGN.md: "NaN or out-of-range values
are a fault, never a torque").  Every encode advances that frame's counter, so
two calls never produce a repeat (a repeat would be rejected as stale).  One
:class:`RigProtocol` belongs to one sending thread; it is not thread-safe.

The validator never raises on bad input from the bus; it returns ``None`` and
counts the reason.  NaN cannot arrive from the bus (every signal is an integer
raw value times a finite scale), so "NaN" is not a decode-side reason; the
DBC's integer signals are the reason it cannot be smuggled in, and the encoders
refuse it on the way out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any, NamedTuple

import can

from ..errors import RigError
from ..phases import Phase

# --------------------------------------------------------------------------- protocol constants
#: DBC node names (BU_) of the three parties on the bus.
NODE_SIMULATOR = "Simulator"
NODE_RIG = "Rig"
NODE_DISPLAY = "Display"

#: Every frame is CAN classic with 8 data bytes (hw/README.md, "Frames").
FRAME_LENGTH_BYTES = 8
#: 11-bit (standard) identifiers only.
STANDARD_ID_MAX = 0x7FF

#: Name of the rolling-counter signal present in every frame, and its width.
COUNTER_SIGNAL = "counter"
COUNTER_BITS = 4
COUNTER_MODULO = 1 << COUNTER_BITS
#: Largest accepted counter advance: 1 is the next frame, 2..7 mean 1..6 frames
#: were lost; 0 (a repeat) and 8..15 (an old frame) are stale.
MAX_COUNTER_STEP = COUNTER_MODULO // 2 - 1

#: Name of the checksum signal; it must occupy the whole of the last byte.
CHECKSUM_SIGNAL = "checksum"
CHECKSUM_BYTE = FRAME_LENGTH_BYTES - 1
CHECKSUM_START_BIT = 8 * CHECKSUM_BYTE
CHECKSUM_BITS = 8

#: CRC-8/SAE-J1850 parameters (poly x^8+x^4+x^3+x^2+1, not reflected).
CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF
#: The catalogue check value: CRC-8/SAE-J1850 of b"123456789".
CRC8_CHECK_VALUE = 0x4B

#: Relative slack on DBC min/max, the same rule cantools applies in strict encoding:
#: a value may exceed a limit by ``|scale| * LIMIT_SLACK`` (float rounding only).
LIMIT_SLACK = 1e-6


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8_sae_j1850(data: bytes | bytearray, crc: int = CRC8_INIT, *, final: bool = True) -> int:
    """CRC-8/SAE-J1850 of ``data`` (table-driven).  ``crc8_sae_j1850(b"123456789") == 0x4B``.

    With ``final=False`` the running register is returned without the final xor,
    so a computation can continue from it (``crc=...``).
    """
    table = _CRC8_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ CRC8_XOR_OUT if final else crc


def _id_bytes(frame_id: int) -> bytes:
    """The 11-bit frame ID as folded into the checksum: low byte, then high byte (bits 8-10)."""
    return bytes((frame_id & 0xFF, (frame_id >> 8) & 0x07))


def crc8_frame(frame_id: int, data: bytes | bytearray) -> int:
    """The checksum of a frame (hw/README.md, "Checksum"): CRC-8/SAE-J1850 over the
    frame ID (low byte, high byte) followed by data bytes 0..6."""
    crc = crc8_sae_j1850(_id_bytes(frame_id), final=False)
    return crc8_sae_j1850(bytes(data[:CHECKSUM_BYTE]), crc)


# --------------------------------------------------------------------------- names shared with the DBC
#: VisualCue.phase (DBC ``VAL_ 48 phase``): the project's trial phases, checked against the DBC at load.
TrialPhase = Phase


class FaultCode(IntEnum):
    """SimFault.code / RigFault.code (DBC ``VAL_ 32/33 code``); checked against the DBC at load."""

    NONE = 0
    WATCHDOG = 1
    BAD_FRAME = 2
    ESTOP = 3
    OVER_TORQUE = 4
    BUS_ERROR = 5
    OUT_OF_RANGE = 6
    OVER_TRAVEL = 7
    OVER_TEMPERATURE = 8
    SHUTDOWN = 9
    INTERNAL = 10


class MotorCommand(NamedTuple):
    """Simulator -> rig, every 1 ms.  Positive torque pushes the pedal toward rest."""

    torque_nm: float
    enable: bool
    pedal_counter: int  # counter of the PedalState this command answers (round-trip measurement)
    counter: int


class PedalState(NamedTuple):
    """Rig -> simulator, every 1 ms.  ``force_n`` is None unless ``force_valid``."""

    stroke_m: float
    force_n: float | None
    rig_ok: bool
    end_stop: bool
    estop_pressed: bool
    force_valid: bool
    motor_enabled: bool
    fault: bool
    counter: int


class Fault(NamedTuple):
    """SimFault (sender "Simulator") or RigFault (sender "Rig")."""

    sender: str
    code: FaultCode
    active: bool
    detail: int
    counter: int


class VisualCue(NamedTuple):
    """Simulator -> display, 20 Hz."""

    visual_angle_rad: float
    speed_m_s: float
    phase: TrialPhase
    counter: int


class RigStatus(NamedTuple):
    """Rig -> simulator, 10 Hz: identity and health."""

    protocol_version: int
    motor_temperature_c: int
    can_tx_errors: int
    can_rx_errors: int
    torque_limit_nm: float
    counter: int


Frame = MotorCommand | PedalState | Fault | VisualCue | RigStatus

#: DBC message name -> the NamedTuple it decodes into.
FRAME_TYPES: dict[str, type] = {
    "MotorCommand": MotorCommand,
    "PedalState": PedalState,
    "SimFault": Fault,
    "RigFault": Fault,
    "VisualCue": VisualCue,
    "RigStatus": RigStatus,
}
#: Tuple fields that are not DBC signals (filled from the DBC's transmitter node).
_DERIVED_FIELDS = {"sender"}
#: DBC signal name -> the IntEnum that must match its VAL_ table.
ENUMS: dict[str, type[IntEnum]] = {"phase": TrialPhase, "code": FaultCode}
#: The fault frame each node transmits.
FAULT_FRAME_OF_NODE = {NODE_SIMULATOR: "SimFault", NODE_RIG: "RigFault"}


# --------------------------------------------------------------------------- compiled layout
@dataclass(frozen=True, slots=True)
class SignalLayout:
    """One signal as compiled from the DBC (Intel byte order only)."""

    name: str
    start: int  # bit, LSB first, as in the DBC
    length: int  # bits
    signed: bool
    scale: float
    offset: float
    minimum: float  # physical, from the DBC
    maximum: float
    raw_min: int  # the raw range that decodes within [minimum, maximum]
    raw_max: int
    unit: str
    kind: str  # "float" | "int" | "bool" | "enum"
    enum: type[IntEnum] | None
    mask: int = 0  # derived: (1 << length) - 1
    _lo: float = 0.0  # derived: minimum and maximum with cantools' slack
    _hi: float = 0.0

    def __post_init__(self) -> None:
        slack = abs(self.scale) * LIMIT_SLACK
        object.__setattr__(self, "mask", (1 << self.length) - 1)
        object.__setattr__(self, "_lo", self.minimum - slack)
        object.__setattr__(self, "_hi", self.maximum + slack)

    def to_raw(self, value: Any, frame: str) -> int:
        """Physical value -> raw integer, exactly as cantools rounds it; ValueError if not encodable."""
        if self.kind == "bool":
            if value is True or value is False or value in (0, 1):
                return int(value)
            raise ValueError(f"{frame}.{self.name} must be a bool, got {value!r}")
        if self.kind == "enum":
            assert self.enum is not None
            try:
                raw = int(self.enum(value))
            except (ValueError, TypeError):
                allowed = ", ".join(m.name.lower() for m in self.enum)
                raise ValueError(f"{frame}.{self.name} = {value!r} is not one of: {allowed}") from None
            if not self.raw_min <= raw <= self.raw_max:
                raise ValueError(f"{frame}.{self.name} = {value!r} is outside the DBC range "
                                 f"[{self.raw_min}, {self.raw_max}] (hw/pedal_rig.dbc)")
            return raw
        try:
            if isinstance(value, (str, bytes, bytearray)):
                raise TypeError
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{frame}.{self.name} must be a number, got {value!r}") from None
        if not (self._lo <= v <= self._hi):  # also False for NaN
            what = "is not a finite number" if not math.isfinite(v) else "is out of range"
            raise ValueError(
                f"{frame}.{self.name} = {v!r} {self.unit} {what}; "
                f"allowed [{self.minimum}, {self.maximum}] (hw/pedal_rig.dbc)"
            )
        return round((v - self.offset) / self.scale)

    def from_raw(self, raw: int) -> Any:
        """Raw integer -> physical value, exactly as cantools computes it."""
        if self.kind == "bool":
            return bool(raw)
        if self.kind == "enum":
            assert self.enum is not None
            return self.enum(raw)
        if self.scale == 1 and self.offset == 0:
            return raw
        return raw * self.scale + self.offset


class FrameLayout:
    """One DBC message compiled for fast packing; built only by :meth:`RigProtocol.from_dbc`."""

    __slots__ = (
        "name", "frame_id", "cycle_time_s", "sender", "receivers", "tuple_type",
        "signals", "_fields", "_decoders", "_counter", "_crc_seed", "_build",
    )

    def __init__(self, name: str, frame_id: int, cycle_time_s: float | None, sender: str,
                 receivers: frozenset[str], tuple_type: type, signals: tuple[SignalLayout, ...]) -> None:
        self.name = name
        self.frame_id = frame_id
        self.cycle_time_s = cycle_time_s
        self.sender = sender
        self.receivers = receivers
        self.tuple_type = tuple_type
        self.signals = signals
        by_name = {s.name: s for s in signals}
        self._counter = by_name[COUNTER_SIGNAL]
        # Payload signals in tuple-field order (everything but counter, checksum and derived fields).
        payload = [f for f in tuple_type._fields if f not in _DERIVED_FIELDS and f != COUNTER_SIGNAL]
        self._fields = tuple(by_name[f] for f in payload)
        # Per payload signal: start, mask, sign bit (0 if unsigned), raw limits, scale, offset and a
        # look-up table (bool/enum values indexed by raw - raw_min) or None (linear scaling).
        self._decoders = tuple(
            (
                sg.start, sg.mask, (1 << (sg.length - 1)) if sg.signed else 0, sg.raw_min, sg.raw_max,
                sg.scale, sg.offset,
                tuple(sg.from_raw(r) for r in range(sg.raw_min, sg.raw_max + 1))
                if sg.kind in ("bool", "enum") else None,
            )
            for sg in self._fields
        )
        self._crc_seed = crc8_sae_j1850(_id_bytes(frame_id), final=False)
        self._build = _BUILDERS.get(tuple_type, _build_plain)

    def signal(self, name: str) -> SignalLayout:
        """The compiled signal ``name`` (KeyError if this frame has none)."""
        for sig in self.signals:
            if sig.name == name:
                return sig
        raise KeyError(f"{self.name} has no signal {name!r}")

    # -- packing
    def pack(self, values: tuple[Any, ...] | list[Any], counter: int) -> bytearray:
        """Pack physical ``values`` (in tuple-field order, without counter) into 8 bytes with
        ``counter`` and the checksum filled in.  ValueError if a value is not encodable."""
        if len(values) != len(self._fields):
            raise ValueError(f"{self.name} takes {len(self._fields)} values, got {len(values)}")
        word = (counter & self._counter.mask) << self._counter.start
        name = self.name
        for sig, value in zip(self._fields, values):
            word |= (sig.to_raw(value, name) & sig.mask) << sig.start
        data = bytearray(word.to_bytes(FRAME_LENGTH_BYTES, "little"))
        crc = self._crc_seed
        table = _CRC8_TABLE
        for i in range(CHECKSUM_BYTE):
            crc = table[crc ^ data[i]]
        data[CHECKSUM_BYTE] = crc ^ CRC8_XOR_OUT
        return data

    def pack_mapping(self, values: Mapping[str, Any], counter: int) -> bytearray:
        """Like :meth:`pack`, from a ``{signal name: physical value}`` mapping."""
        return self.pack([values[s.name] for s in self._fields], counter)

    def checksum_ok(self, data: bytes | bytearray) -> bool:
        crc = self._crc_seed
        table = _CRC8_TABLE
        for i in range(CHECKSUM_BYTE):
            crc = table[crc ^ data[i]]
        return (crc ^ CRC8_XOR_OUT) == data[CHECKSUM_BYTE]

    def unpack(self, data: bytes | bytearray) -> tuple[Any, int] | None:
        """Decode 8 bytes into (NamedTuple, counter), or None if a raw value is outside the
        DBC limits.  Does not check the checksum (see :meth:`checksum_ok`)."""
        word = int.from_bytes(data, "little")
        out = []
        append = out.append
        for start, mask, sign, raw_min, raw_max, scale, offset, table in self._decoders:
            raw = (word >> start) & mask
            if raw & sign:
                raw -= sign << 1
            if raw < raw_min or raw > raw_max:
                return None
            # raw * scale + offset is exactly cantools' LinearConversion.raw_to_scaled
            append(raw * scale + offset if table is None else table[raw - raw_min])
        counter = (word >> self._counter.start) & self._counter.mask
        return self._build(self, out, counter), counter

    def message(self, data: bytearray) -> can.Message:
        return can.Message(arbitration_id=self.frame_id, data=data, is_extended_id=False,
                           dlc=FRAME_LENGTH_BYTES, check=False)


def _build_plain(layout: FrameLayout, values: list[Any], counter: int) -> Any:
    return layout.tuple_type(*values, counter)


_PS_FORCE = PedalState._fields.index("force_n")
_PS_FORCE_VALID = PedalState._fields.index("force_valid")


def _build_pedal_state(layout: FrameLayout, values: list[Any], counter: int) -> PedalState:
    if not values[_PS_FORCE_VALID]:
        values[_PS_FORCE] = None  # the optional force sensor: no value unless force_valid
    return PedalState(*values, counter)


def _build_fault(layout: FrameLayout, values: list[Any], counter: int) -> Fault:
    return Fault(layout.sender, *values, counter)


_BUILDERS: dict[type, Callable[[FrameLayout, list[Any], int], Any]] = {
    PedalState: _build_pedal_state,
    Fault: _build_fault,
}


# --------------------------------------------------------------------------- receiving
@dataclass(slots=True)
class FrameCounts:
    """What a :class:`FrameValidator` has seen.  ``ignored`` and ``lost`` are not rejections."""

    accepted: int = 0
    ignored: int = 0  # frames with an ID this node does not receive (cheap, not a rejection)
    lost: int = 0  # frames missing, inferred from counter gaps of accepted frames
    bad_format: int = 0  # remote, error or CAN FD frame on one of our IDs
    bad_length: int = 0  # DLC or payload length not 8
    bad_checksum: int = 0
    stale_counter: int = 0  # repeated or old counter
    out_of_range: int = 0  # a raw value outside the DBC min/max (or an undefined enum value)
    last_rejected_id: int = -1  # CAN ID of the most recent rejection (for FaultCode.BAD_FRAME)

    @property
    def rejected(self) -> int:
        return self.bad_format + self.bad_length + self.bad_checksum + self.stale_counter + self.out_of_range

    def as_dict(self) -> dict[str, int]:
        d = asdict(self)
        d["rejected"] = self.rejected
        return d


class FrameValidator:
    """Checks and decodes the frames one node receives (those whose DBC receivers include it).

    :meth:`decode` returns the decoded NamedTuple, or None: for an unrelated ID
    (counted as ``ignored``, one dict lookup), or for a rejected frame, counted
    by reason in :attr:`counts`.  Checks, in order: frame format, length,
    checksum, DBC limits, counter.  Only accepted frames move the counter
    reference, so a rejected frame never makes a later one look stale.
    """

    __slots__ = ("node", "counts", "_layouts", "_last_counter")

    def __init__(self, layouts: Mapping[int, FrameLayout], node: str) -> None:
        self.node = node
        self._layouts = dict(layouts)
        self._last_counter: dict[int, int] = {}
        self.counts = FrameCounts()

    @property
    def frame_ids(self) -> frozenset[int]:
        return frozenset(self._layouts)

    @property
    def frame_names(self) -> frozenset[str]:
        return frozenset(lay.name for lay in self._layouts.values())

    def resync(self, frame_id: int | None = None) -> None:
        """Forget the counter reference (all IDs, or one): the next valid frame is accepted
        whatever its counter.  Call after your watchdog fired (hw/README.md, "Counter")."""
        if frame_id is None:
            self._last_counter.clear()
        else:
            self._last_counter.pop(frame_id, None)

    def decode(self, msg: can.Message) -> Frame | None:
        layout = self._layouts.get(msg.arbitration_id)
        counts = self.counts
        if layout is None or msg.is_extended_id:
            counts.ignored += 1
            return None
        fid = layout.frame_id
        if msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            counts.bad_format += 1
            counts.last_rejected_id = fid
            return None
        data = msg.data
        if data is None or len(data) != FRAME_LENGTH_BYTES or msg.dlc != FRAME_LENGTH_BYTES:
            counts.bad_length += 1
            counts.last_rejected_id = fid
            return None
        if not layout.checksum_ok(data):
            counts.bad_checksum += 1
            counts.last_rejected_id = fid
            return None
        decoded = layout.unpack(data)
        if decoded is None:
            counts.out_of_range += 1
            counts.last_rejected_id = fid
            return None
        frame, counter = decoded
        last = self._last_counter.get(fid)
        if last is not None:
            step = (counter - last) % COUNTER_MODULO
            if step == 0 or step > MAX_COUNTER_STEP:
                counts.stale_counter += 1
                counts.last_rejected_id = fid
                return None
            counts.lost += step - 1
        self._last_counter[fid] = counter
        counts.accepted += 1
        return frame


# --------------------------------------------------------------------------- the protocol
def _compile_signal(msg_name: str, sig: Any, path: Path) -> SignalLayout:
    def bad(why: str) -> RigError:
        return RigError(f"rig DBC invalid: {path}: {msg_name}.{sig.name}: {why}")

    if sig.byte_order != "little_endian":
        raise bad("only Intel (little-endian) signals are supported")
    if sig.is_float:
        raise bad("float signals are not supported (integers only, so NaN cannot be sent)")
    if sig.is_multiplexer or sig.multiplexer_ids:
        raise bad("multiplexed signals are not supported")
    if sig.start + sig.length > 8 * FRAME_LENGTH_BYTES:
        raise bad("signal runs past the 8-byte frame")
    scale, offset = sig.scale, sig.offset
    if scale == 0:
        raise bad("scale is 0")
    lo_bits = -(1 << (sig.length - 1)) if sig.is_signed else 0
    hi_bits = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    minimum = sig.minimum if sig.minimum is not None else min(lo_bits * scale + offset, hi_bits * scale + offset)
    maximum = sig.maximum if sig.maximum is not None else max(lo_bits * scale + offset, hi_bits * scale + offset)
    if scale < 0:
        raise bad("negative scale is not supported")
    slack = abs(scale) * LIMIT_SLACK

    def phys(r: int) -> float:
        return r * scale + offset

    # raw_min: the smallest raw that decodes to >= minimum (within cantools' slack); raw_max likewise.
    raw_min = max(lo_bits, math.ceil((minimum - offset) / scale - 0.5))
    while raw_min <= hi_bits and phys(raw_min) < minimum - slack:
        raw_min += 1
    while raw_min - 1 >= lo_bits and phys(raw_min - 1) >= minimum - slack:
        raw_min -= 1
    raw_max = min(hi_bits, math.floor((maximum - offset) / scale + 0.5))
    while raw_max >= lo_bits and phys(raw_max) > maximum + slack:
        raw_max -= 1
    while raw_max + 1 <= hi_bits and phys(raw_max + 1) <= maximum + slack:
        raw_max += 1
    if raw_min > raw_max:
        raise bad(f"min/max [{minimum}, {maximum}] leave no raw value in {sig.length} bits")

    enum = None
    choices = sig.choices or {}
    if choices:
        kind = "enum"
        enum = ENUMS.get(sig.name)
        if enum is None:
            raise bad("has a VAL_ table but bbw_sim.rig.codec has no enum for it")
        dbc_names = {int(k): str(v).upper() for k, v in choices.items()}
        py_names = {int(m): m.name for m in enum}
        if dbc_names != py_names:
            raise bad(f"VAL_ table {dbc_names} does not match {enum.__name__} {py_names}")
        missing = [r for r in range(raw_min, raw_max + 1) if r not in dbc_names]
        if missing:
            raise bad(f"raw values {missing} lie within min/max but have no VAL_ name")
    elif sig.length == 1 and scale == 1 and offset == 0:
        kind = "bool"
    elif float(scale).is_integer() and float(offset).is_integer():
        kind = "int"  # cantools decodes these as int (LinearIntegerConversion)
        scale, offset = int(scale), int(offset)
    else:
        kind = "float"
    return SignalLayout(sig.name, sig.start, sig.length, sig.is_signed, scale, offset,
                        float(minimum), float(maximum), raw_min, raw_max, sig.unit or "", kind, enum)


def _compile_message(msg: Any, path: Path) -> FrameLayout:
    name = msg.name

    def bad(why: str) -> RigError:
        return RigError(f"rig DBC invalid: {path}: message {name}: {why}")

    tuple_type = FRAME_TYPES[name]
    if msg.is_extended_frame or msg.frame_id > STANDARD_ID_MAX:
        raise bad("must use an 11-bit standard ID")
    if msg.length != FRAME_LENGTH_BYTES or getattr(msg, "is_fd", False):
        raise bad(f"must be a CAN classic frame of {FRAME_LENGTH_BYTES} bytes")
    if len(msg.senders) != 1:
        raise bad(f"needs exactly one transmitter node, has {msg.senders}")
    signals = tuple(_compile_signal(name, s, path) for s in msg.signals)
    by_name = {s.name: s for s in signals}
    want = (set(tuple_type._fields) - _DERIVED_FIELDS) | {CHECKSUM_SIGNAL}
    if set(by_name) != want:
        raise bad(f"signals {sorted(by_name)} do not match {tuple_type.__name__} + checksum {sorted(want)}")
    ctr, crc = by_name[COUNTER_SIGNAL], by_name[CHECKSUM_SIGNAL]
    if ctr.length != COUNTER_BITS or ctr.signed or ctr.start + ctr.length > CHECKSUM_START_BIT:
        raise bad(f"'{COUNTER_SIGNAL}' must be {COUNTER_BITS} unsigned bits within bytes 0..6")
    if (crc.start, crc.length, crc.signed) != (CHECKSUM_START_BIT, CHECKSUM_BITS, False):
        raise bad(f"'{CHECKSUM_SIGNAL}' must be the whole of byte {CHECKSUM_BYTE}")
    used = 0
    for s in signals:
        bits = s.mask << s.start
        if used & bits:
            raise bad(f"signal {s.name} overlaps another signal")
        used |= bits
    cycle = msg.cycle_time / 1000.0 if msg.cycle_time else None
    receivers = frozenset(msg.receivers)
    return FrameLayout(name, msg.frame_id, cycle, msg.senders[0], receivers, tuple_type, signals)


class RigProtocol:
    """The rig protocol as compiled from the DBC, plus this node's transmit counters.

    Build with :meth:`from_dbc`.  ``node`` is the DBC node this process plays
    (``"Simulator"``, or ``"Rig"`` for the virtual plant); it decides which
    fault frame :meth:`encode_fault` sends and which frames :meth:`receiver`
    accepts.  The encoders for the other direction work too (tests, tools).
    """

    def __init__(self, path: Path, db: Any, layouts: dict[str, FrameLayout], node: str) -> None:
        self.path = path
        self.db = db  # the cantools database, for tools and tests
        self.node = node
        self.layouts = layouts
        self.version = int(db.version)
        self._tx_counter = {lay.frame_id: 0 for lay in layouts.values()}
        self._mc = layouts["MotorCommand"]
        self._ps = layouts["PedalState"]
        self._vc = layouts["VisualCue"]
        self._rs = layouts["RigStatus"]
        self._fault = layouts[FAULT_FRAME_OF_NODE[node]] if node in FAULT_FRAME_OF_NODE else None

    @classmethod
    def from_dbc(cls, path: str | Path, node: str = NODE_SIMULATOR) -> "RigProtocol":
        """Read and compile the DBC.  Any problem is one :class:`RigError` line naming the file."""
        import cantools  # imported here: only start-up pays for it

        p = Path(path)
        if not p.is_file():
            raise RigError(f"rig DBC not found: {p} (config key 'dbc', relative to the repository root)")
        try:
            db = cantools.database.load_file(str(p), database_format="dbc", strict=True)
        except Exception as exc:  # cantools raises several parse/format error types
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise RigError(f"rig DBC invalid: {p}: {first}") from None
        try:
            version = int(db.version)
        except (TypeError, ValueError):
            raise RigError(f"rig DBC invalid: {p}: VERSION must be an integer protocol version, got {db.version!r}") from None
        if not 0 <= version <= 255:
            raise RigError(f"rig DBC invalid: {p}: VERSION {version} does not fit RigStatus.protocol_version")
        nodes = {n.name for n in db.nodes}
        if node not in nodes:
            raise RigError(f"rig DBC {p} has no node '{node}'; nodes: {', '.join(sorted(nodes))}")
        names = {m.name for m in db.messages}
        missing = sorted(set(FRAME_TYPES) - names)
        if missing:
            raise RigError(f"rig DBC invalid: {p}: missing messages {', '.join(missing)}")
        layouts = {m.name: _compile_message(m, p) for m in db.messages if m.name in FRAME_TYPES}
        ids = sorted(lay.frame_id for lay in layouts.values())
        if len(set(ids)) != len(ids):
            raise RigError(f"rig DBC invalid: {p}: two messages share a frame ID")
        return cls(p, db, layouts, node)

    # -- transmit
    def _encode(self, layout: FrameLayout, values: tuple[Any, ...]) -> can.Message:
        # Pack first, so a ValueError does not consume a counter value.
        fid = layout.frame_id
        data = layout.pack(values, self._tx_counter[fid])
        self._tx_counter[fid] = (self._tx_counter[fid] + 1) % COUNTER_MODULO
        return layout.message(data)

    def encode_motor_command(self, torque_nm: float, enable: bool, pedal_counter: int = 0) -> can.Message:
        """MotorCommand; ValueError (nothing to send) if torque is NaN, infinite or beyond the DBC range.
        ``pedal_counter`` echoes the counter of the PedalState this command answers."""
        return self._encode(self._mc, (torque_nm, enable, pedal_counter))

    def disable_frame(self) -> can.Message:
        """The frame every exit path sends first: MotorCommand torque 0, enable 0 (next counter)."""
        return self._encode(self._mc, (0.0, False, 0))

    def encode_pedal_state(self, stroke_m: float, force_n: float | None = None, *, rig_ok: bool = True,
                           end_stop: bool = False, estop_pressed: bool = False,
                           motor_enabled: bool = False, fault: bool = False) -> can.Message:
        """PedalState; ``force_n=None`` sends force_valid=0 and force 0."""
        valid = force_n is not None
        return self._encode(self._ps, (stroke_m, force_n if valid else 0.0, rig_ok, end_stop,
                                       estop_pressed, valid, motor_enabled, fault))

    def encode_visual_cue(self, visual_angle_rad: float, speed_m_s: float, phase: TrialPhase | int) -> can.Message:
        return self._encode(self._vc, (visual_angle_rad, speed_m_s, phase))

    def encode_fault(self, code: FaultCode | int, active: bool = True, detail: int = 0) -> can.Message:
        """This node's fault frame (SimFault from the simulator, RigFault from the rig)."""
        if self._fault is None:
            raise ValueError(f"node '{self.node}' sends no fault frame")
        return self._encode(self._fault, (code, active, detail))

    def encode_rig_status(self, motor_temperature_c: float, can_tx_errors: int, can_rx_errors: int,
                          torque_limit_nm: float, protocol_version: int | None = None) -> can.Message:
        pv = self.version if protocol_version is None else protocol_version
        return self._encode(self._rs, (pv, motor_temperature_c, can_tx_errors, can_rx_errors, torque_limit_nm))

    # -- receive
    def receiver(self, node: str | None = None) -> FrameValidator:
        """A fresh :class:`FrameValidator` for the frames ``node`` (default: this node) receives."""
        node = self.node if node is None else node
        layouts = {lay.frame_id: lay for lay in self.layouts.values() if node in lay.receivers}
        if not layouts:
            raise ValueError(f"no frame in {self.path} is received by node '{node}'")
        return FrameValidator(layouts, node)

    def next_counter(self, name: str) -> int:
        """The counter the next frame ``name`` from this node will carry."""
        return self._tx_counter[self.layouts[name].frame_id]

    def layout(self, name: str) -> FrameLayout:
        return self.layouts[name]

    def frame_id(self, name: str) -> int:
        return self.layouts[name].frame_id
