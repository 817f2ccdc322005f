"""The virtual pedal-motor plant: ``bbw-sim plant --rig CONFIG``, a separate process on the bus.

It stands in for the AC-motor rig in CI and keeps the rig side of the
protocol exactly as hw/README.md states it, so a rig builder can read this
file as a reference implementation:

every 1 ms
  1. receive: MotorCommand (validated: length, checksum, counter, range),
     VisualCue (what the subject sees), SimFault;
  2. watchdog: no valid MotorCommand for ``watchdog_s`` (5 ms) -> torque 0,
     RigFault(WATCHDOG), and the re-arm latch: the motor stays off until it has
     seen enable=0 and then enable=1 again;
  3. torque applied = the command if enabled, armed and fresh, clipped to the
     rig's own torque limit; zero otherwise;
  4. step the pedal-motor mechanics with the simulated driver's leg on them
     (:class:`bbw_sim.trial.PlantCore`), the driver braking on the VisualCue;
  5. send PedalState (stroke, pad force, status bits, counter, checksum).

The plant measures the loop's round trip: each MotorCommand echoes the
counter of the PedalState it answers; the plant knows when it sent that state.
"""

from __future__ import annotations

import json
import math
import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RigError, UserError
from ..io.rtlog import RealtimeLog
from ..phases import Phase
from ..rt import DEFAULT_FIFO_PRIORITY, STOP, MonotonicClock, RateScheduler, RealtimeOptions
from ..trial import PlantCore, SimConfig, TrialSpec
from .bus import drain, load_protocol, open_bus
from .protocol import COUNTER_MODULO, NODE_RIG, FaultCode, MotorCommand, VisualCue

PLANT_COLUMNS = ("t_s", "torque_applied_nm", "torque_commanded_nm", "command_age_s", "pedal_stroke_m",
                 "pad_force_n", "cns_command_m", "watchdog_fault")
# The PedalState ranges, the fault repeat period and the RigStatus period are the DBC's
# (proto.signal_range, proto.period_s): never retyped here.
MOTOR_TEMPERATURE_C = 40.0  # degC, the virtual motor's (constant) temperature
RT_CAPACITY = 1 << 20  # round-trip samples kept
PARENT_CHECK_S = 0.1  # s, how often a --with-plant plant checks that its simulator is still there


@dataclass
class PlantStats:
    round_trip_s: list[float] = field(default_factory=list)
    commands: int = 0
    watchdog_faults: int = 0
    rejected: dict[str, int] = field(default_factory=dict)


class VirtualRig:
    """The rig side of one control tick, without the clock or the bus (testable in-process)."""

    def __init__(self, cfg: SimConfig, spec: TrialSpec, proto: Any) -> None:
        self.cfg = cfg
        self.spec = spec
        self.proto = proto
        self.rx = proto.receiver()
        self.core = PlantCore(cfg, spec)
        self.dt = cfg.dt
        self.watchdog_s = cfg.plant.watchdog_s
        self.torque_limit_nm = cfg.controller.max_torque_nm
        self.stroke_range_m = proto.signal_range("PedalState", "stroke_m")
        self.force_range_n = proto.signal_range("PedalState", "force_n")
        self.last_cmd: MotorCommand | None = None
        self.last_cmd_t = -math.inf
        self.latched = False  # re-arm latch after a fault
        self.seen_disable = False
        self.watchdog = False
        self.torque_nm = 0.0
        self.sent_at = [math.nan] * COUNTER_MODULO  # PedalState counter -> send time (bus clock, epoch s)
        self.answered = [True] * COUNTER_MODULO
        self.rt = np.full(RT_CAPACITY, np.nan)
        self.n_rt = 0
        self.trial_t0: float | None = None
        self.phase = Phase.IDLE
        self.faults = 0
        self.pending_counter = 0
        self.over_torque = False

    def sent(self, counter: int, stamp: float) -> None:
        """Record when PedalState ``counter`` left (call right after bus.send)."""
        self.sent_at[counter] = stamp
        self.answered[counter] = False

    def receive(self, msg: Any, now: float, t: float) -> None:
        f = self.rx.decode(msg)
        if f is None:
            return
        if type(f) is MotorCommand:
            self.last_cmd = f
            self.last_cmd_t = now
            if not f.enable:
                self.seen_disable = True
            c = f.pedal_counter
            if not self.answered[c]:
                self.answered[c] = True
                if self.n_rt < RT_CAPACITY:
                    # receive timestamp (kernel) minus the time the answered PedalState was sent
                    self.rt[self.n_rt] = msg.timestamp - self.sent_at[c]
                    self.n_rt += 1
        elif type(f) is VisualCue:
            phase = Phase(int(f.phase))
            if phase is Phase.FOLLOWING and self.phase not in (Phase.FOLLOWING, Phase.BRAKING):
                self.trial_t0 = t  # a trial starts: the driver's clock starts
                self.core = PlantCore(self.cfg, self.spec)
            self.phase = phase
            if self.trial_t0 is not None and phase in (Phase.FOLLOWING, Phase.BRAKING, Phase.STOPPED):
                self.core.see(t - self.trial_t0, f.visual_angle_rad, f.speed_m_s)

    def step(self, now: float, t: float) -> tuple[Any, tuple]:
        """Apply the torque rule, step the mechanics, return (PedalState frame, log row)."""
        age = now - self.last_cmd_t
        fresh = age <= self.watchdog_s
        if not fresh and self.last_cmd is not None and not self.watchdog:
            self.watchdog = True
            self.latched = True
            self.seen_disable = False
            self.faults += 1
        if fresh and self.watchdog:
            self.watchdog = False
        cmd = self.last_cmd
        if self.latched and fresh and self.seen_disable and cmd is not None and cmd.enable:
            self.latched = False  # re-armed: enable=0 then enable=1
        if cmd is not None and fresh and cmd.enable and not self.latched:
            if abs(cmd.torque_nm) > self.torque_limit_nm:
                # hw/README.md rig rule 5: beyond the rig's own limit -> not applied, fault, latch
                self.over_torque = True
                self.latched = True
                self.seen_disable = False
                self.faults += 1
                self.torque_nm = 0.0
            else:
                self.torque_nm = cmd.torque_nm
        else:
            self.torque_nm = 0.0
        tt = (t - self.trial_t0) if self.trial_t0 is not None else 0.0
        stroke = self.core.tick(tt, self.torque_nm, self.dt)
        s = self.core.state
        f_lo, f_hi = self.force_range_n
        x_lo, x_hi = self.stroke_range_m
        force = min(max(s.contact_force_n, f_lo), f_hi)
        x = min(max(stroke, x_lo), x_hi)
        end_stop = stroke <= 0.0 or stroke >= self.cfg.pedal.max_stroke_m
        counter = self.proto.next_counter("PedalState")
        # fault: a fault is active now (commands stale); the re-arm latch alone is not a fault
        # motor_enabled: the drive applies the command (armed, enabled, fresh); the simulator re-arms a
        # latched rig when it commands enable=1 and keeps seeing motor_enabled=0 (hw/README.md)
        applying = cmd is not None and fresh and bool(cmd.enable) and not self.latched
        msg = self.proto.encode_pedal_state(x, force, rig_ok=True, end_stop=end_stop,
                                            motor_enabled=applying, fault=self.watchdog)
        self.pending_counter = counter
        row = (t, self.torque_nm, cmd.torque_nm if cmd is not None else math.nan,
               age if math.isfinite(age) else math.nan, stroke, s.contact_force_n, self.core.x0_m,
               1.0 if self.watchdog else 0.0)
        return msg, row


def run_plant(cfg: SimConfig, spec: TrialSpec, rig_path: str | Path, seconds: float | None = None,
              log_dir: str | Path | None = None, stats_path: str | Path | None = None,
              fifo: bool = True, exit_with_parent: bool = False) -> int:
    rig = cfg.rig
    proto = load_protocol(cfg, node=NODE_RIG)
    bus = open_bus(rig, source=rig_path, receive_ids=proto.receiver().frame_ids)
    rate = cfg.control_rate_hz
    plant = VirtualRig(cfg, spec, proto)
    log = RealtimeLog(log_dir, stem="plant", columns=PLANT_COLUMNS) if log_dir else None
    clock = MonotonicClock()
    sched = RateScheduler(clock, rate,
                          realtime=RealtimeOptions(fifo_priority=DEFAULT_FIFO_PRIORITY if fifo else None,
                                                   cpus=None if cfg.plant.loop_cpu is None
                                                   else frozenset({cfg.plant.loop_cpu})))
    status_every = max(1, int(round(proto.period_s("RigStatus") * rate)))
    fault_every = max(1, int(round(proto.period_s("RigFault") * rate)))
    k = [0]
    fault_active = [False]
    parent = os.getppid()
    parent_check_every = int(rate * PARENT_CHECK_S)

    def control(t: float) -> object:
        now = clock.now()
        for msg in drain(bus):
            plant.receive(msg, now, t)
        frame, row = plant.step(now, t)
        bus.send(frame)
        plant.sent(plant.pending_counter, time.time())
        if plant.watchdog and (not fault_active[0] or k[0] % fault_every == 0):
            age_ms = min(65535, int((now - plant.last_cmd_t) * 1000))
            bus.send(proto.encode_fault(FaultCode.WATCHDOG, True, age_ms))
            fault_active[0] = True
        elif fault_active[0] and not plant.watchdog:
            bus.send(proto.encode_fault(FaultCode.WATCHDOG, False))
            fault_active[0] = False
        if plant.over_torque:
            bus.send(proto.encode_fault(FaultCode.OVER_TORQUE, True))
            plant.over_torque = False
        if k[0] % status_every == 0:
            bus.send(proto.encode_rig_status(MOTOR_TEMPERATURE_C, 0, 0, plant.torque_limit_nm))
        if log is not None:
            log.row(row)
        k[0] += 1
        if exit_with_parent and k[0] % parent_check_every == 0 and os.getppid() != parent:
            return STOP  # started by a simulator that has died (--with-plant)
        return None

    sched.add_task("plant", control, rate)
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: sched.request_stop())
    cpu0 = time.process_time()
    wall0 = time.perf_counter()
    try:
        sched.run(duration_s=seconds)
    finally:
        plant.torque_nm = 0.0
        try:
            bus.send(proto.encode_fault(FaultCode.SHUTDOWN, True))
        except Exception:  # noqa: BLE001 - best effort on the way out
            pass
        bus.shutdown()
        if log is not None:
            log.close()
        if stats_path:
            wall = time.perf_counter() - wall0
            rt = plant.rt[: plant.n_rt]
            stats = {
                "round_trip_s": _percentiles(rt),
                "round_trip_samples": int(rt.size),
                "cpu_fraction": (time.process_time() - cpu0) / wall if wall > 0 else math.nan,
                "watchdog_faults": plant.faults,
                "frames": plant.rx.counts.as_dict(),
                "timing": sched.stats().summary(),
                "setup": list(sched.setup_lines) + list(sched.setup_warnings),
            }
            Path(stats_path).write_text(json.dumps(stats, default=float, indent=1))
    return 0


def _percentiles(a: np.ndarray) -> dict[str, float]:
    if a.size == 0:
        return {"p50": math.nan, "p99": math.nan, "max": math.nan}
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}
