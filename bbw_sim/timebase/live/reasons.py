"""Why the simulator's link stops the torque: one enum, each reason with everything said of it.

Each :class:`LinkFault` is the reason as it is logged (its value, e.g. ``"estop"`` in trial.jsonl's
``fault`` events and the report's ``aborted``), the SimFault code the simulator sends on the bus
while it lasts, its number on the experimenter's live monitor and its UDP stream (fixed, so a plot
means the same next year: a new reason gets the next number), whether it aborts the run at once
(someone else on the bus, or a rig that does what we did not ask), and its text for a person.
"""

from __future__ import annotations

from enum import StrEnum

from ...rig.protocol import FaultCode


class LinkFault(StrEnum):
    """A link fault reason; a ``str``, so it compares, hashes and serialises as its logged name."""

    number: int
    code: FaultCode
    fatal: bool

    def __new__(cls, value: str, number: int, code: FaultCode, fatal: bool) -> LinkFault:
        member = str.__new__(cls, value)
        member._value_ = value
        member.number, member.code, member.fatal = number, code, fatal
        return member

    PEDAL_STATE_WATCHDOG = "pedal_state_watchdog", 1, FaultCode.WATCHDOG, False
    ESTOP = "estop", 2, FaultCode.ESTOP, False
    RIG_FAULT = "rig_fault", 3, FaultCode.INTERNAL, False
    RIG_NOT_APPLYING = "rig_not_applying", 4, FaultCode.INTERNAL, False
    FOREIGN_SENDER = "foreign_sender", 5, FaultCode.SECOND_SENDER, True
    SECOND_RIG_SENDER = "second_rig_sender", 6, FaultCode.SECOND_SENDER, True
    RIG_FRAMES_REJECTED = "rig_frames_rejected", 7, FaultCode.BAD_FRAME, True
    IMPLAUSIBLE_STROKE = "implausible_stroke", 8, FaultCode.OUT_OF_RANGE, True
    RIG_SESSION = "rig_session", 9, FaultCode.SECOND_SENDER, True
    TORQUE_MISMATCH = "torque_mismatch", 10, FaultCode.TORQUE_MISMATCH, True
    MOTOR_FEEDBACK_WATCHDOG = "motor_feedback_watchdog", 11, FaultCode.WATCHDOG, False
    IMPLAUSIBLE_FORCE = "implausible_force", 12, FaultCode.OUT_OF_RANGE, True

    @property
    def text(self) -> str:
        """The reason for a person: ``torque mismatch``."""
        return self.value.replace("_", " ")


#: Reasons that abort the run at once.
FATAL = frozenset(r for r in LinkFault if r.fatal)
#: reason -> the SimFault code the simulator sends while it lasts
FAULT_CODES = {r: r.code for r in LinkFault}
#: reason -> its number on the live monitor (None, no fault: 0)
FAULT_NUMBERS: dict[str | None, int] = {None: 0} | {r: r.number for r in LinkFault}
