"""The simulator's end of one live tick, without the clock or the bus: :class:`SimulatorLink`.

Per tick it decides whether the link to the rig is healthy (a fresh, valid
PedalState within ``controller.watchdog_s``, no E-stop, no rig fault), runs
:meth:`bbw_sim.trial.SimCore.tick` with that decision, and hands back the
MotorCommand to send and the log row.  Testable in-process: frames in, frames out.
"""

from __future__ import annotations

import math
from typing import Any

from ...rig.protocol import Fault, FaultCode, PedalState
from ...trial import LogRow, SimConfig, SimCore, TrialSpec

NAN = math.nan
REARM_WAIT_S = 0.005  # s of enable=1 answered by motor_enabled=0 before the simulator re-arms the rig
REARM_DISABLE_FRAMES = 2  # enable=0 frames of the re-arm handshake (then enable=1 again)
#: link fault reason -> the SimFault code the simulator sends while it lasts
FAULT_CODES = {"pedal_state_watchdog": FaultCode.WATCHDOG, "estop": FaultCode.ESTOP, "rig_fault": FaultCode.INTERNAL}


class SimulatorLink:
    """The simulator's end of one tick, without the clock or the bus (testable in-process)."""

    def __init__(self, cfg: SimConfig, spec: TrialSpec, proto: Any) -> None:
        self.cfg = cfg
        self.proto = proto
        self.rx = proto.receiver()
        # the VisualCue ranges are the DBC's: a cue is clamped into them, never refused mid-trial
        self._cue_ranges = (proto.signal_range("VisualCue", "visual_angle_rad"),
                            proto.signal_range("VisualCue", "speed_m_s"))
        self.own_ids = frozenset(proto.layout(n).frame_id for n in ("MotorCommand", "VisualCue", "SimFault"))
        self.watchdog_s = cfg.controller.watchdog_s
        self.sim = SimCore(cfg, spec)
        self.last: PedalState | None = None
        self.last_t = -math.inf
        self.last_rx_stamp = math.nan  # the PedalState's receive timestamp (bus clock, epoch s)
        self.fault: str | None = None
        self.fault_since = math.nan
        self.rig_fault = False
        self.estop = False
        self.events: list[tuple[str, dict]] = []
        self.fault_log: list[str] = []  # the reason of every fault, in order
        self.rearm_wait_ticks = max(1, int(round(REARM_WAIT_S * cfg.control_rate_hz)))
        self._enabled_ticks = 0  # consecutive ticks we have commanded enable=1
        self._rearm_left = 0  # enable=0 frames still to send in a re-arm handshake
        self._fault_seen = False  # a fault reported by any frame since the last tick
        self.rearms = 0

    def new_trial(self, spec: TrialSpec) -> None:
        self.sim = SimCore(self.cfg, spec)

    def receive(self, msg: Any, now: float) -> Any:
        f = self.rx.decode(msg)
        if f is None:
            return None
        if type(f) is PedalState:
            self.last = f
            self.last_t = now
            self.last_rx_stamp = msg.timestamp
            if f.fault:
                self._fault_seen = True
        elif type(f) is Fault:
            self.rig_fault = bool(f.active)
            if f.active:
                self._fault_seen = True
        return f

    def step(self, t: float, now: float, estop: bool = False) -> tuple[Any, LogRow]:
        """One tick: safety decision, SimCore.tick, the MotorCommand to send and the log row."""
        last = self.last
        reason = None
        if last is None or now - self.last_t > self.watchdog_s:
            reason = "pedal_state_watchdog"
        elif estop or self.estop or last.estop_pressed:
            reason = "estop"
        elif self.rig_fault or last.fault or not last.rig_ok or self._fault_seen:
            # _fault_seen: a fault bit or RigFault in any frame since the last tick, even if a newer
            # frame has cleared it -- the rig may have latched and needs our enable=0 (rig rule 4)
            reason = "rig_fault"
        self._fault_seen = False
        if reason != self.fault:
            if reason is not None:
                self.events.append(("fault", {"t_s": t, "reason": reason,
                                              "last_pedal_state_age_s": now - self.last_t
                                              if math.isfinite(self.last_t) else None}))
                self.fault_since = t
                self.fault_log.append(reason)
                if reason == "pedal_state_watchdog":
                    self.rx.resync()
            else:
                self.events.append(("recovered", {"t_s": t, "reason": self.fault}))
            self.fault = reason
        if reason == "estop":
            self.estop = True  # latched for the rest of the trial
        ok = reason is None
        if ok and self._rearm_left == 0 and self._enabled_ticks >= self.rearm_wait_ticks \
                and not last.motor_enabled:
            # the rig latched (a fault we did not see, e.g. its watchdog in a stall of ours) and waits
            # for enable=0 then enable=1 (hw/README.md, rig rule 4): do that handshake
            self._rearm_left = REARM_DISABLE_FRAMES
            self.rearms += 1
            self.events.append(("rearm", {"t_s": t}))
        if self._rearm_left > 0:
            self._rearm_left -= 1
            ok = False
            self._enabled_ticks = 0
        elif ok:
            self._enabled_ticks += 1
        else:
            self._enabled_ticks = 0
        stroke = last.stroke_m if last is not None else 0.0
        force = last.force_n if (last is not None and last.force_n is not None) else NAN
        age = now - self.last_t if last is not None else NAN
        row = self.sim.tick(t, stroke, ok, force, NAN, age)
        msg = self.proto.encode_motor_command(self.sim.torque_nm, ok, last.counter if last is not None else 0)
        return msg, row

    def cue(self) -> Any:
        angle, speed, phase = self.sim.cue()
        (a_lo, a_hi), (v_lo, v_hi) = self._cue_ranges
        return self.proto.encode_visual_cue(min(max(angle, a_lo), a_hi), min(max(speed, v_lo), v_hi), phase)
