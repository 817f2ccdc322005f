"""Checking and decoding what one node receives: :class:`FrameValidator` and its :class:`FrameCounts`.

Frame integrity (hw/README.md, "Checksum" and "Counter"): a receiver accepts a
counter 1..MAX_COUNTER_STEP ahead of the last accepted one (a gap means frames
were lost; counted, not rejected); the same counter (a repeat) or one further
ahead (an old frame) is stale and rejected.  The validator never raises on bad
input from the bus; it returns ``None`` and counts the reason.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import can

from .frames import COUNTER_MODULO, FRAME_LENGTH_BYTES, MAX_COUNTER_STEP, Frame
from .layout import FrameLayout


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
