"""The rig's rules for the MotorCommands it receives: :class:`CommandGuard` (hw/README.md, "Rig rules").

This is the part of a rig's firmware that stands between the bus and the motor
drive, written once here without the clock or the bus so that the virtual
plant runs it and tests (and the reference C implementation in hw/c/) can feed
it the same frames.  Per control tick the rig calls :meth:`CommandGuard.receive`
for every frame that arrived, then :meth:`CommandGuard.step` once, which
returns the torque to apply.  The rules, in the order they are checked:

R1  validity: length, checksum, DBC range, counter (:class:`~.protocol.FrameValidator`); after a
    gap of more than ``MAX_COUNTER_STEP - 0.5`` periods (receive timestamps) since the last
    accepted MotorCommand, the counter reference starts anew (frames may have been lost).
R1b one command per tick (no fault): in a tick in which more than one valid MotorCommand of
    the locked session arrived, none of them is applied: the torque holds the previous tick's
    value (it never moves toward any of them), or drops to zero at once if one of them is a
    disable frame or a command of exactly 0 N*m; the hold lasts until a tick with exactly one
    such command.  A forged command that arrives in the same tick as a genuine one is thus never
    applied, and the next genuine command, whose counter the forged one has used, latches R2.
    Genuine commands arrive several in one tick only after a stall of the rig (queued frames)
    or a late frame (jitter): a held tick, not a fault.
R2  one sender (fault ``second_sender``, latched):
    - more than :data:`RATE_SLACK_FRAMES` MotorCommand frames (valid or not) above
      the DBC rate within :data:`RATE_WINDOW_PERIODS` periods (a second source
      doubles the rate).  Only standard (11-bit) frames with the MotorCommand ID
      count: a 29-bit frame with the same number is another frame, which the
      validator ignores.  A receive timestamp earlier than the previous one (the
      bus clock stepped back, e.g. by NTP) restarts the window from that frame.
      A disable frame (enable=0, 0 N*m) of the locked session whose counter is
      exactly one past the previous command's does not count (the simulator's exit
      burst repeats it; it can only stop the motor);
    - a standard frame on an ID only the rig sends (PedalState, MotorFeedback,
      RigFault, RigStatus): another node speaks for the rig.  A bus that loops a
      node's own frames back (udp_multicast) must have them filtered out by the
      caller first (:class:`~.plant.VirtualRig` does, by echo matching);
    - a MotorCommand with a valid checksum but a stale counter (a repeat or an
      old one: with one sender on CAN that cannot happen, with two it does at once);
    - a valid MotorCommand whose session differs from the one the rig is locked
      to.  The rig locks to the session of the first valid MotorCommand and
      unlocks only when its watchdog fires.
R3  repeated rejections (fault ``bad_frame``, latched): :data:`BAD_FRAME_REJECTS`
    rejected frames of one ID within :data:`BAD_FRAME_WINDOW_S` (by ``now``; a ``now``
    earlier than that ID's previous rejection restarts its window).
R4  watchdog (fault ``watchdog``, latched): no valid MotorCommand for more than
    ``watchdog_s``, measured from the newest one's *receive* time (its timestamp on the
    tick clock: :attr:`CommandGuard.stamp_offset_s`), checked every tick, so the torque is
    zero at most ``watchdog_s`` plus one period after the last command was received; the
    counter reference and the session lock are dropped.
R5  torque limits (fault ``over_torque``, latched): a command above
    ``torque_limit_nm`` (pushing the pedal back toward rest) or below
    ``-pull_limit_nm`` (pulling it toward the floor) is not applied.
R6  re-arm: a latched rig applies torque again only after it has seen, from
    the locked session, enable=0 and then enable=1 with fresh commands, and only
    in a tick in which no fault was raised (by the rules or by :meth:`_trip` since
    the last :meth:`step`).  This does not depend on the caller taking the events.
    A second_sender latch is never released by the session locked at its first
    second_sender (a forger with the sniffed session could otherwise answer the
    simulator's exit burst with enable=1): only by another one, which can lock only
    after the watchdog's silence unlocked that session.
R7  slew: the applied torque moves toward an in-limit command by at most
    ``max_slew_nm_per_s * dt`` per tick; it drops to zero at once on a fault, on
    stale commands, on enable=0, and for a command of exactly 0 N*m (zero is the
    safe direction, so it is not slewed; a command of 0.01 N*m is).

Any fault decided in a tick applies in the same tick: the torque returned by
that tick's :meth:`step` is already zero.  While latched, a fault code already
raised during the current latch is not announced again as an onset (a flood that
keeps raising second_sender and bad_frame gives one RigFault frame for each, not
two every tick); :attr:`CommandGuard.code` is still the newest code, and
:attr:`CommandGuard.faults` records each code once per latch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .protocol import FaultCode, MotorCommand
from .protocol.senders import BAD_FRAME_REJECTS, BAD_FRAME_WINDOW_S, RATE_SLACK_FRAMES, RATE_WINDOW_PERIODS, SenderWatch  # noqa: F401 - R2/R3

#: The frames only the rig sends: one of them that the rig did not send is a second sender (R2).
RIG_SENT_FRAMES = ("PedalState", "MotorFeedback", "RigFault", "RigStatus")

# R2's rate and stale-counter signs and R3's rejection window are SenderWatch's (shared with the
# simulator's link); its constants are these rules' constants.


@dataclass(frozen=True)
class RigLimits:
    """The rig's own limits (its firmware's, not the simulator's): plant.yaml for the virtual rig."""

    torque_limit_nm: float  # N*m, the most the drive pushes the pedal back toward rest
    pull_limit_nm: float  # N*m, the most it pulls the pedal toward the floor (a positive number)
    max_slew_nm_per_s: float  # N*m/s
    watchdog_s: float  # s

    @classmethod
    def from_plant(cls, plant: Any) -> RigLimits:
        return cls(plant.torque_limit_nm, plant.pull_limit_nm, plant.max_slew_nm_per_s, plant.watchdog_s)


@dataclass
class GuardEvents:
    """What one tick decided, for the rig to report (RigFault frames)."""

    onsets: list[tuple[FaultCode, int]] = field(default_factory=list)  # (code, detail) raised this tick
    cleared: list[FaultCode] = field(default_factory=list)  # latches released this tick


class CommandGuard:
    """The rig's MotorCommand rules R1-R7 (module docstring), one tick at a time, no clock, no bus."""

    def __init__(self, proto: Any, limits: RigLimits, dt_s: float) -> None:
        self.rx = proto.receiver()
        self.mc_id = proto.frame_id("MotorCommand")
        self.limits = limits
        self.dt_s = dt_s
        self.max_step_nm = limits.max_slew_nm_per_s * dt_s
        self.session: int | None = None  # the session the rig is locked to
        self.last_cmd: MotorCommand | None = None  # the newest valid command of the locked session
        self.last_t = -math.inf
        self.latched = False
        self.code = FaultCode.NONE  # the newest latched fault
        self.watchdog = False  # commands are stale now
        self.seen_disable = False  # enable=0 seen since the latch (R6)
        # R6: the session locked when second_sender latched, which never releases that latch (None: none)
        self.refused_session: int | None = None
        self.torque_nm = 0.0  # applied
        self.applied_counter = 0  # counter of the command applied (or of the newest valid one)
        self.faults: list[FaultCode] = []  # every fault raised, in order (each code once per latch)
        self._latch_codes: set[FaultCode] = set()  # codes raised during the current latch
        self._raised = False  # a fault was raised in this tick (since the last step), R6
        # R1's resync after a gap, R2's rate and stale counter (MotorCommand), R3's rejections (every ID);
        # its windows are bounded like the C rings (BBW_RATE_RING, BBW_REJECT_RING)
        self.watch = SenderWatch(self.rx, dt_s, {self.mc_id}, {self.mc_id: dt_s}, exempt=self._exit_frame)
        self.own_ids = frozenset(proto.frame_id(n) for n in RIG_SENT_FRAMES)  # R2: only the rig sends these
        #: s, the tick clock minus the bus clock of the receive timestamps (``now - time.time()`` for a
        #: plant whose ``now`` is monotonic); None: the timestamps are not on a known clock and a
        #: command counts as received at ``now`` (R4 measured from the tick that read it)
        self.stamp_offset_s: float | None = None
        self._tick_cmds = 0  # R1b: valid commands of the locked session received this tick
        self._tick_zero = False  # R1b: one of them was a disable frame or a command of exactly 0 N*m
        self._tick_zero_counter = 0  # R1b: the counter of this tick's disable/zero command
        self.held = False  # R1b: the newest command came in a tick with more than one: not applied
        self.held_ticks = 0  # R1b: ticks that held (for the plant's statistics)
        self._second: int | None = None  # CAN ID of a second-sender sign seen this tick
        self._bad: int | None = None  # CAN ID that raised bad_frame this tick
        self._events = GuardEvents()

    # ------------------------------------------------------------------ per frame
    def _exit_frame(self, f: Any) -> bool:
        """R2: a disable frame of the locked session (its rate does not count, see the module doc)."""
        return (
            type(f) is MotorCommand
            and not f.enable
            and f.torque_nm == 0.0
            and self.session is not None
            and f.session == self.session
        )

    def receive(self, msg: Any, now: float) -> Any:
        """Validate one received frame (R1) and note the signs R2/R3 look for; returns the decoded frame."""
        fid = msg.arbitration_id
        watch = self.watch
        f = watch.decode(msg, now)
        if watch.rate or watch.stale:
            self._second = fid  # R2: too many commands, or a well-formed one with a counter already had
        if watch.rejected:
            self._bad = fid  # R3
        if f is None:
            if fid in self.own_ids and not msg.is_extended_id:
                self._second = fid  # R2: a frame on an ID only the rig sends, and the rig did not send it
            return None
        if type(f) is MotorCommand:
            if self.session is None:
                self.session = f.session
            elif f.session != self.session:
                self._second = fid  # R2: another simulator's session
                return f
            self.last_cmd = f
            off = self.stamp_offset_s
            self.last_t = now if off is None else min(now, msg.timestamp + off)  # R4: its receive time
            self._tick_cmds += 1
            if not f.enable or f.torque_nm == 0.0:
                self._tick_zero = True
                self._tick_zero_counter = f.counter
            if not f.enable:
                self.seen_disable = True
        return f

    # ------------------------------------------------------------------ per tick
    def _trip(self, code: FaultCode, detail: int = 0) -> None:
        self._raised = True  # R6: no re-arm in this tick
        if code not in self._latch_codes:  # announced once per latch
            self._latch_codes.add(code)
            self._events.onsets.append((code, detail))
            self.faults.append(code)
        if not (self.latched and code is FaultCode.WATCHDOG and self.code is not FaultCode.WATCHDOG):
            # the newest code, except that a watchdog never hides the cause of an existing latch:
            # the simulator re-arms a watchdog latch by itself, any other only with the operator
            self.code = code
        self.latched = True
        self.seen_disable = False
        if code is FaultCode.SECOND_SENDER and self.session is not None and self.refused_session is None:
            # R6: the session locked at the latch's first second_sender: a sender with it may be the forger
            self.refused_session = self.session

    def trip(self, code: FaultCode, detail: int = 0) -> None:
        """A fault the rig finds itself (its E-stop, an over-temperature): latched like the rules' own
        faults, announced once per latch, and already in force in the tick's :meth:`step` that follows.
        Call it every tick while the cause lasts: a tick that raised a fault never re-arms (R6)."""
        self._trip(code, detail)

    def step(self, now: float) -> float:
        """Apply R2-R7 to this tick's frames; returns the torque to apply (N*m)."""
        lim = self.limits
        if self._second is not None:
            self._trip(FaultCode.SECOND_SENDER, self._second)
        if self._bad is not None:
            self._trip(FaultCode.BAD_FRAME, self._bad)
        self._second = None
        self._bad = None
        if self._tick_cmds > 1:
            self.held = True  # R1b: more than one command this tick: none of them is applied
            self.held_ticks += 1
        elif self._tick_cmds == 1:
            self.held = False
        zero = self._tick_zero
        self._tick_cmds = 0
        self._tick_zero = False
        fresh = now - self.last_t <= lim.watchdog_s
        if not fresh and self.last_cmd is not None and not self.watchdog:
            self.watchdog = True
            self._trip(FaultCode.WATCHDOG, min(0xFFFF, int((now - self.last_t) * 1000)))
            self.session = None  # R4: a new sender may lock after a silence
            self.rx.resync(self.mc_id)
        if fresh and self.watchdog:
            self.watchdog = False
        cmd = self.last_cmd
        if (
            self.latched
            and fresh
            and self.seen_disable
            and cmd is not None
            and cmd.enable
            and not self._raised
            and self.session != self.refused_session
        ):
            self.latched = False  # R6: enable=0 then enable=1, and no fault raised in this tick
            self.refused_session = None
            self._events.cleared.append(self.code)
            self.code = FaultCode.NONE
            self._latch_codes.clear()
        target = 0.0
        if cmd is not None and fresh and cmd.enable and not self.latched:
            if cmd.torque_nm > lim.torque_limit_nm or cmd.torque_nm < -lim.pull_limit_nm:
                self._trip(FaultCode.OVER_TORQUE, int(min(0xFFFF, abs(cmd.torque_nm))))  # R5
            elif self.held:
                target = 0.0 if zero else self.torque_nm  # R1b: hold (or off at once), never toward them
            else:
                target = cmd.torque_nm
        if target == 0.0 or self.latched:
            self.torque_nm = 0.0  # R7: off at once (also for a command of exactly 0 N*m: the safe direction)
        else:
            d = target - self.torque_nm
            step = self.max_step_nm
            self.torque_nm += step if d > step else (-step if d < -step else d)
        if cmd is not None:
            # MotorFeedback names the command whose torque is applied: in a held tick (R1b) the one
            # before (its torque is held), or the tick's disable/zero command when it drops to zero
            if not self.held:
                self.applied_counter = cmd.counter
            elif zero:
                self.applied_counter = self._tick_zero_counter
        self._raised = False  # the tick is over: faults raised from now on count for the next one
        return self.torque_nm

    def take_events(self) -> GuardEvents:
        ev, self._events = self._events, GuardEvents()
        return ev

    @property
    def fault_active(self) -> bool:
        """PedalState.fault: the rig holds torque off because of a fault (latched, or commands stale)."""
        return self.latched or self.watchdog

    @property
    def applying(self) -> bool:
        """PedalState.motor_enabled: the drive applies the commanded torque."""
        cmd = self.last_cmd
        return cmd is not None and bool(cmd.enable) and not self.latched and not self.watchdog
