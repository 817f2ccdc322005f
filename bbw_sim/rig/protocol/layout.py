"""Compiling a DBC message into a :class:`FrameLayout` that packs and unpacks with integer shifts.

Byte-for-byte identical to cantools (``tests/rig/test_rig_codec.py`` checks this
with hypothesis) and several times faster, which matters inside the 1 kHz loop.
A DBC that the fast packer cannot represent exactly (big-endian, float or
multiplexed signals, overlapping bits, a counter or checksum in the wrong
place, a VAL_ table that disagrees with our enum) is refused with one line.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import Any

import can

from ...errors import RigError
from .crc import _CRC8_TABLE, CRC8_XOR_OUT, _id_bytes, crc8_sae_j1850
from .frames import (
    _DERIVED_FIELDS,
    CHECKSUM_BITS,
    CHECKSUM_BYTE,
    CHECKSUM_SIGNAL,
    CHECKSUM_START_BIT,
    COUNTER_BITS,
    COUNTER_SIGNAL,
    ENUMS,
    FRAME_LENGTH_BYTES,
    FRAME_TYPES,
    LIMIT_SLACK,
    STANDARD_ID_MAX,
    Fault,
    PedalState,
)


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
                raise ValueError(
                    f"{frame}.{self.name} = {value!r} is outside the DBC range "
                    f"[{self.raw_min}, {self.raw_max}] (hw/pedal_rig.dbc)"
                )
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
        "name",
        "frame_id",
        "cycle_time_s",
        "sender",
        "receivers",
        "tuple_type",
        "signals",
        "_fields",
        "_decoders",
        "_counter",
        "_crc_seed",
        "_build",
    )

    def __init__(
        self,
        name: str,
        frame_id: int,
        cycle_time_s: float | None,
        sender: str,
        receivers: frozenset[str],
        tuple_type: type,
        signals: tuple[SignalLayout, ...],
    ) -> None:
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
                sg.start,
                sg.mask,
                (1 << (sg.length - 1)) if sg.signed else 0,
                sg.raw_min,
                sg.raw_max,
                sg.scale,
                sg.offset,
                tuple(sg.from_raw(r) for r in range(sg.raw_min, sg.raw_max + 1))
                if sg.kind in ("bool", "enum")
                else None,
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
        return can.Message(
            arbitration_id=self.frame_id, data=data, is_extended_id=False, dlc=FRAME_LENGTH_BYTES, check=False
        )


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


# --------------------------------------------------------------------------- compiling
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
    return SignalLayout(
        sig.name,
        sig.start,
        sig.length,
        sig.is_signed,
        scale,
        offset,
        float(minimum),
        float(maximum),
        raw_min,
        raw_max,
        sig.unit or "",
        kind,
        enum,
    )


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
