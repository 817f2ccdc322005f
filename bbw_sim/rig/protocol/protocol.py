"""The protocol facade: :class:`RigProtocol`, the DBC compiled, plus this node's transmit counters."""

from __future__ import annotations

import hashlib
import secrets
from pathlib import Path
from typing import Any

import can

from ...errors import RigError
from .frames import COUNTER_MODULO, FAULT_FRAME_OF_NODE, FRAME_TYPES, NODE_SIMULATOR, FaultCode, TrialPhase
from .layout import FrameLayout, _compile_message
from .validator import FrameValidator

#: MotorCommand.session is 1..SESSION_MAX (0 means "no session" in MotorFeedback).
SESSION_MAX = 0xFFFF


def new_session() -> int:
    """A random session number for one simulator run (hw/README.md, "One sender")."""
    return 1 + secrets.randbelow(SESSION_MAX)


class RigProtocol:
    """The rig protocol as compiled from the DBC, plus this node's transmit counters.

    Build with :meth:`from_dbc`.  ``node`` is the DBC node this process plays
    (``"Simulator"``, or ``"Rig"`` for the virtual plant); it decides which
    fault frame :meth:`encode_fault` sends and which frames :meth:`receiver`
    accepts.  The encoders for the other direction work too (tests, tools).
    """

    def __init__(self, path: Path, db: Any, layouts: dict[str, FrameLayout], node: str, sha256: str = "") -> None:
        self.path = path
        self.sha256 = sha256  # of the DBC file's bytes: logged with every trial
        self.db = db  # the cantools database, for tools and tests
        self.node = node
        self.layouts = layouts
        self.version = int(db.version)
        self._tx_counter = {lay.frame_id: 0 for lay in layouts.values()}
        self._mc = layouts["MotorCommand"]
        self._mf = layouts["MotorFeedback"]
        self.session = 1  # the simulator sets its own (new_session()) before it sends
        self._ps = layouts["PedalState"]
        self._vc = layouts["VisualCue"]
        self._rs = layouts["RigStatus"]
        self._fault = layouts[FAULT_FRAME_OF_NODE[node]] if node in FAULT_FRAME_OF_NODE else None

    @classmethod
    def from_dbc(cls, path: str | Path, node: str = NODE_SIMULATOR) -> RigProtocol:
        """Read and compile the DBC.  Any problem is one :class:`RigError` line naming the file."""
        import cantools  # imported here: only start-up pays for it

        p = Path(path)
        if not p.is_file():
            raise RigError(
                f"rig DBC not found: {p} (rig config key 'dbc': absolute, or relative to the rig file's folder)"
            )
        try:
            db = cantools.database.load_file(str(p), database_format="dbc", strict=True)
        except Exception as exc:  # cantools raises several parse/format error types
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise RigError(f"rig DBC invalid: {p}: {first}") from None
        try:
            version = int(db.version)
        except (TypeError, ValueError):
            raise RigError(
                f"rig DBC invalid: {p}: VERSION must be an integer protocol version, got {db.version!r}"
            ) from None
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
        return cls(p, db, layouts, node, hashlib.sha256(p.read_bytes()).hexdigest())

    # -- transmit
    def _encode(self, layout: FrameLayout, values: tuple[Any, ...]) -> can.Message:
        # Pack first, so a ValueError does not consume a counter value.
        fid = layout.frame_id
        data = layout.pack(values, self._tx_counter[fid])
        self._tx_counter[fid] = (self._tx_counter[fid] + 1) % COUNTER_MODULO
        return layout.message(data)

    def encode_motor_command(
        self, torque_nm: float, enable: bool, pedal_counter: int = 0, session: int | None = None
    ) -> can.Message:
        """MotorCommand; ValueError (nothing to send) if torque is NaN, infinite or beyond the DBC range.
        ``pedal_counter`` echoes the counter of the PedalState this command answers; ``session``
        defaults to :attr:`session`."""
        return self._encode(self._mc, (torque_nm, enable, pedal_counter, self.session if session is None else session))

    def disable_frame(self) -> can.Message:
        """The frame every exit path sends first: MotorCommand torque 0, enable 0 (next counter)."""
        return self._encode(self._mc, (0.0, False, 0, self.session))

    def encode_motor_feedback(self, torque_applied_nm: float, command_counter: int, session: int) -> can.Message:
        """MotorFeedback (rig -> simulator): the torque applied, the command and the session it answers."""
        return self._encode(self._mf, (torque_applied_nm, command_counter, session))

    def encode_pedal_state(
        self,
        stroke_m: float,
        force_n: float | None = None,
        *,
        rig_ok: bool = True,
        end_stop: bool = False,
        estop_pressed: bool = False,
        motor_enabled: bool = False,
        fault: bool = False,
    ) -> can.Message:
        """PedalState; ``force_n=None`` sends force_valid=0 and force 0."""
        valid = force_n is not None
        return self._encode(
            self._ps,
            (stroke_m, force_n if valid else 0.0, rig_ok, end_stop, estop_pressed, valid, motor_enabled, fault),
        )

    def encode_visual_cue(self, visual_angle_rad: float, speed_m_s: float, phase: TrialPhase | int) -> can.Message:
        return self._encode(self._vc, (visual_angle_rad, speed_m_s, phase))

    def encode_fault(self, code: FaultCode | int, active: bool = True, detail: int = 0) -> can.Message:
        """This node's fault frame (SimFault from the simulator, RigFault from the rig)."""
        if self._fault is None:
            raise ValueError(f"node '{self.node}' sends no fault frame")
        return self._encode(self._fault, (code, active, detail))

    def encode_rig_status(
        self,
        motor_temperature_c: float,
        can_tx_errors: int,
        can_rx_errors: int,
        torque_limit_nm: float,
        protocol_version: int | None = None,
    ) -> can.Message:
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

    # -- what the DBC states (never retyped in Python)
    def period_s(self, name: str) -> float:
        """s, the DBC cycle time (GenMsgCycleTime) of frame ``name``; RigError if it has none."""
        period = self.layouts[name].cycle_time_s
        if period is None:
            raise RigError(f"rig DBC {self.path}: {name} has no GenMsgCycleTime")
        return period

    def signal_range(self, frame: str, signal: str) -> tuple[float, float]:
        """(minimum, maximum) of a signal, physical units, as the DBC states them."""
        sig = self.layouts[frame].signal(signal)
        return sig.minimum, sig.maximum
