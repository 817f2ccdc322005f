"""The pedal rig's CAN protocol, with the layout read from ``hw/pedal_rig.dbc``.

The DBC file is the single source of truth for IDs, bit positions, scaling,
limits, units and enumerations (hw/README.md, "Frames"), read as cantools
reads it.  Nothing here declares a bit position: at start-up
:meth:`RigProtocol.from_dbc` reads the DBC with cantools and compiles each
message into a :class:`FrameLayout` (start bit, length, signedness, scale,
offset, raw limits) that packs and unpacks with integer shifts.  The compiled
packer is byte-for-byte identical to cantools (``tests/rig/test_rig_codec.py``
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
    proto.session = new_session()                              # the simulator's session (random, 1..65535)
    msg = proto.encode_motor_command(torque_nm, enable)        # ValueError on NaN / range
    msg = proto.disable_frame()                                # torque 0, enable 0
    msg = proto.encode_motor_feedback(torque_applied_nm, command_counter, session)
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

What each costs, beside cantools' own encode and decode, is printed by
``python -m bbw_sim.bench.micro`` (and by ``bbw-sim bench``); see the docs'
benchmarks.

Encoders raise :class:`ValueError` for NaN, infinite or out-of-range values:
the caller must never send such a frame (NaN or out-of-range values are a
fault, never a torque).  Every encode advances that frame's counter, so
two calls never produce a repeat (a repeat would be rejected as stale).  One
:class:`RigProtocol` belongs to one sending thread; it is not thread-safe.

The validator never raises on bad input from the bus; it returns ``None`` and
counts the reason.  NaN cannot arrive from the bus (every signal is an integer
raw value times a finite scale), so "NaN" is not a decode-side reason; the
DBC's integer signals are the reason it cannot be smuggled in, and the encoders
refuse it on the way out.

One concern per module, the way cantools splits its database package:
:mod:`.frames` (names, enums, geometry), :mod:`.crc` (the checksum),
:mod:`.layout` (DBC message -> fast packer), :mod:`.validator` (what a node
accepts), :mod:`.protocol` (the facade).
"""

from .crc import CRC8_CHECK_VALUE, CRC8_INIT, CRC8_POLY, CRC8_XOR_OUT, crc8_frame, crc8_sae_j1850
from .frames import (
    CHECKSUM_BITS,
    CHECKSUM_BYTE,
    CHECKSUM_SIGNAL,
    CHECKSUM_START_BIT,
    COUNTER_BITS,
    COUNTER_MODULO,
    COUNTER_SIGNAL,
    ENUMS,
    FAULT_FRAME_OF_NODE,
    FRAME_LENGTH_BYTES,
    FRAME_TYPES,
    LIMIT_SLACK,
    MAX_COUNTER_STEP,
    NODE_DISPLAY,
    NODE_RIG,
    NODE_SIMULATOR,
    STANDARD_ID_MAX,
    Fault,
    FaultCode,
    Frame,
    MotorCommand,
    MotorFeedback,
    PedalState,
    RigStatus,
    TrialPhase,
    VisualCue,
)
from .layout import FrameLayout, SignalLayout
from .protocol import SESSION_MAX, RigProtocol, new_session
from .validator import FrameCounts, FrameValidator
