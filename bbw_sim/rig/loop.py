"""The real-time shell: the simulator's 1 kHz loop against a rig (or the virtual plant) over CAN.

Each control tick (ros2_control style: read -> update -> write):

  read    drain the bus; keep the newest valid PedalState (the validator rejects
          bad length, checksum, stale counter, out-of-range values and counts why);
  safety  no valid PedalState for ``watchdog_s`` (5 ms), an E-stop (display key,
          or the rig's E-stop bit), or a rig fault: torque zero at once and a
          logged fault; a fault lasting ``ABORT_AFTER_S`` aborts the trial;
  update  :meth:`bbw_sim.study.SimCore.tick`: pedal feel -> torque, brake chain,
          ABS, vehicle, lead car, scenario events;
  write   MotorCommand (echoing the PedalState counter it answers); every 50th
          tick the VisualCue frame and the display snapshot.

Logging never happens in the loop: rows and raw frames go into shared-memory
rings that a writer process drains (:mod:`bbw_sim.io.rtlog`).  Every exit path
-- the end of the trial, Ctrl-C, SIGTERM, an exception, a bus error -- sends the
disable frame first.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..errors import RigError, UserError
from ..io.rtlog import RealtimeLog
from ..phases import Phase
from ..rt import DEFAULT_FIFO_PRIORITY, STOP, MonotonicClock, RateScheduler, RealtimeOptions
from ..rt.procstat import cpu_seconds
from ..study import SimCore, StudyConfig, TrialSpec
from .bus import drain, load_protocol, open_bus
from ..display.channels import EventKind
from .codec import Fault, FaultCode, PedalState

NAN = math.nan
EXIT_INTERRUPTED = 130  # exit status after Ctrl-C / SIGTERM (the shell's convention for SIGINT)
ABORT_AFTER_S = 1.0  # s, a rig fault lasting this long aborts the trial (torque is zero from the first 5 ms)
CONNECT_TIMEOUT_S = 10.0  # s, to wait for the first PedalState (a plant process needs a moment to start)
CONNECT_POLL_S = 0.001  # s, disable frames are sent at this period while waiting
DISABLE_REPEATS = 3  # the disable frame is sent this many times on the way out
PLANT_STOP_TIMEOUT_S = 5.0  # s
REARM_WAIT_S = 0.005  # s of enable=1 answered by motor_enabled=0 before the simulator re-arms the rig
REARM_DISABLE_FRAMES = 2  # enable=0 frames of the re-arm handshake (then enable=1 again)
HEALTH_CHECK_S = 0.1  # s, how often the loop checks that the log writer and the display are alive
MESSAGE_PAUSED = 3  # config/display.yaml messages: the pause banner
FAULT_REPEAT_S = 0.1  # s, an active SimFault is repeated this often (hw/README.md)
FAULT_CODES = {"pedal_state_watchdog": FaultCode.WATCHDOG, "estop": FaultCode.ESTOP, "rig_fault": FaultCode.INTERNAL}
FRAMES_FILE = "trial.blf"  # raw CAN frames (python-can BLF; can.LogReader reads it)
BETWEEN_TRIALS_S = 0.2  # s of phase END between back-to-back bench trials
ARM_S = 0.3  # s the link must be healthy (fresh PedalState, no fault) before the trial starts: the phase lock settles
PHASE_MARGIN_S = 150e-6  # s, the loop ticks this long after the rig's PedalState arrives (arrival jitter margin)
PHASE_TOLERANCE_S = 100e-6  # s, re-align when the median age of the newest PedalState strays further
PHASE_WINDOW_TICKS = 100  # ticks of PedalState ages per median


class PhaseLock:
    """Keeps the loop's ticks just after the rig's PedalState arrivals (round trip < one period).

    Fed, each tick, the age of the newest PedalState (now minus its receive
    timestamp); every ``window`` ticks it compares the median age with the
    margin and returns the delay that puts the next ticks ``margin`` after
    the arrivals (never an earlier deadline: see RateScheduler.shift_phase).
    It also follows a rig whose clock drifts against ours.
    """

    def __init__(self, period_s: float, margin_s: float = PHASE_MARGIN_S, tolerance_s: float = PHASE_TOLERANCE_S,
                 window: int = PHASE_WINDOW_TICKS) -> None:
        self.period_s = period_s
        self.margin_s = margin_s
        self.tolerance_s = tolerance_s
        self.window = window
        self._ages: list[float] = []
        self.shifts = 0

    def update(self, age_s: float) -> float:
        if not (0.0 <= age_s < 2.0 * self.period_s):
            return 0.0
        self._ages.append(age_s % self.period_s)
        if len(self._ages) < self.window:
            return 0.0
        self._ages.sort()
        med = self._ages[len(self._ages) // 2]
        self._ages.clear()
        if abs(med - self.margin_s) <= self.tolerance_s:
            return 0.0
        self.shifts += 1
        return (self.margin_s - med) % self.period_s


class SimulatorLink:
    """The simulator's end of one tick, without the clock or the bus (testable in-process)."""

    def __init__(self, cfg: StudyConfig, spec: TrialSpec, proto: Any) -> None:
        self.cfg = cfg
        self.proto = proto
        self.rx = proto.receiver()
        self.own_ids = frozenset(proto.layout(n).frame_id for n in ("MotorCommand", "VisualCue", "SimFault"))
        self.watchdog_s = cfg.rig.controller.watchdog_s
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
        self.rearm_wait_ticks = max(1, int(round(REARM_WAIT_S * cfg.rig.control_rate_hz)))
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

    def step(self, t: float, now: float, estop: bool = False) -> tuple[Any, tuple]:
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
        return self.proto.encode_visual_cue(min(angle, math.pi), max(0.0, speed), phase)


def start_plant(cfg: StudyConfig, spec: TrialSpec, rig_path: Path, stats_path: Path | None = None,
                log_dir: Path | None = None) -> subprocess.Popen:
    """Start ``bbw-sim plant`` as its own process (on the same bus)."""
    cmd = [sys.executable, "-m", "bbw_sim.cli"]
    cfg_dir = cfg.files["vehicle"].parent
    cmd += ["--config-dir", str(cfg_dir), "--scenario", str(cfg.files["scenario"])]
    cmd += ["plant", "--rig", str(rig_path), "--model", str(spec.model), "--seed", str(spec.seed),
            "--exit-with-parent"]
    if stats_path is not None:
        cmd += ["--stats", str(stats_path)]
    if log_dir is not None:
        cmd += ["--log-dir", str(log_dir)]
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL)


def stop_plant(proc: subprocess.Popen | None) -> None:
    if proc is None or proc.poll() is not None:
        return
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(PLANT_STOP_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _send(bus: Any, log: RealtimeLog | None, msg: Any, now: float) -> None:
    bus.send(msg)
    if log is not None:
        log.frame(now, msg, received=False)


def _disable(bus: Any, proto: Any) -> None:
    """hw/README.md, simulator rule 5: the disable frame first, then SimFault shutdown."""
    try:
        for _ in range(DISABLE_REPEATS):
            bus.send(proto.disable_frame())
        bus.send(proto.encode_fault(FaultCode.SHUTDOWN, True))
    except Exception:  # noqa: BLE001 - the bus may be the thing that failed; the rig's watchdog covers it
        return


def wait_for_rig(bus: Any, link: SimulatorLink, proto: Any, clock: MonotonicClock, timeout_s: float,
                 plant: subprocess.Popen | None, what: str) -> None:
    """Send disable frames until the rig's first valid PedalState arrives."""
    t_end = clock.now() + timeout_s
    while clock.now() < t_end:
        if plant is not None and plant.poll() is not None:
            raise RigError(f"the plant process exited with status {plant.returncode} before answering on {what}")
        bus.send(proto.disable_frame())
        for msg in drain(bus):
            if type(link.receive(msg, clock.now())) is PedalState:
                return
        time.sleep(CONNECT_POLL_S)
    raise RigError(f"no PedalState from the rig on {what} within {timeout_s:.0f} s: is it powered, connected "
                   f"and on the same bitrate? (hw/README.md)")


@dataclass
class LoopReport:
    result: Any
    stats: Any
    link: SimulatorLink
    summaries: list[dict]
    aborted: str | None
    cpu_fraction: float
    wall_s: float
    writer_cpu_fraction: float


def run_loop(cfg: StudyConfig, spec: TrialSpec, rig_path: Path, out: Path, *, with_plant: bool,
             seconds: float | None = None, back_to_back: bool = False, plant_stats: Path | None = None,
             display: Any = None, on_tick: Callable[[SimulatorLink], None] | None = None,
             fifo: bool = True) -> LoopReport:
    """Run the real-time loop: one trial (or back-to-back trials for ``seconds``, for the bench)."""
    rig = cfg.rig
    proto = load_protocol(rig)
    bus = open_bus(rig, source=rig_path, receive_ids=proto.receiver().frame_ids)
    what = f"{rig.bus.interface}:{rig.bus.channel}"
    plant = None
    log: RealtimeLog | None = None
    link = SimulatorLink(cfg, spec, proto)
    clock = MonotonicClock()
    sched = RateScheduler(clock, rig.control_rate_hz,
                          realtime=RealtimeOptions(fifo_priority=DEFAULT_FIFO_PRIORITY if fifo else None,
                                                   cpus=None if rig.loop_cpu is None else frozenset({rig.loop_cpu}),
                                                   lock_memory=rig.lock_memory))
    every = cfg.display_every
    summaries: list[dict] = []
    state = {"k": 0, "aborted": None, "between": 0, "seed": spec.seed, "emitted": 0, "arming": 0, "k_arm": 0,
             "k_all": 0, "paused": False}
    period = 1.0 / rig.control_rate_hz
    arm_ticks = max(1, int(round(ARM_S * rig.control_rate_hz)))
    lock = PhaseLock(period)
    fault_every = max(1, int(round(FAULT_REPEAT_S * rig.control_rate_hz)))
    health_every = max(1, int(round(HEALTH_CHECK_S * rig.control_rate_hz)))
    wall_clock = time.time
    between_ticks = int(BETWEEN_TRIALS_S * rig.control_rate_hz)
    estop_flag = getattr(display, "estop", None)

    try:
        log = RealtimeLog(out, frames_file=FRAMES_FILE, rate_hz=rig.control_rate_hz)
        if with_plant:
            plant = start_plant(cfg, spec, rig_path, plant_stats)
        wait_for_rig(bus, link, proto, clock, CONNECT_TIMEOUT_S, plant, what)
        log.event("trial", t_s=0.0, mode="real-time", rig=rig.name, bus=what, **link.sim.metadata())

        def control(t: float) -> object:
            now = clock.now()
            for msg in drain(bus):
                if msg.arbitration_id not in link.own_ids:
                    log.frame(now, msg, received=True)
                link.receive(msg, now)
            shift = lock.update(wall_clock() - link.last_rx_stamp)
            if shift:
                sched.shift_phase(shift)
            estop = estop_flag.is_set() if estop_flag is not None else False
            if state["arming"] < arm_ticks:
                # arming: enable=0 until the rig has been healthy for ARM_S, then the trial starts
                last = link.last
                healthy = last is not None and now - link.last_t <= link.watchdog_s and not last.fault \
                    and not link.rig_fault
                state["arming"] = state["arming"] + 1 if healthy else 0
                _send(bus, log, proto.disable_frame(), now)
                if (state["k_arm"] % every) == 0:
                    _send(bus, log, proto.encode_visual_cue(0.0, 0.0, Phase.IDLE), now)
                state["k_arm"] += 1
                if t > CONNECT_TIMEOUT_S:
                    state["aborted"] = "rig_not_healthy"
                    return STOP
                return None
            if display is not None and state["k_all"] % every == 0:
                for ev in display.events.poll():
                    if ev.kind == EventKind.PAUSE:
                        state["paused"] = not state["paused"]
                        log.event("pause" if state["paused"] else "resume", t_s=state["k"] * period)
            state["k_all"] += 1
            if state["paused"]:
                # paused: the motor off, the world and the trial clock frozen
                _send(bus, log, proto.disable_frame(), now)
                if state["k_all"] % every == 0:
                    display.publish(link.sim, state["k"] * period, estop, message=MESSAGE_PAUSED)
                return None
            # trial time counts the ticks the world has stepped: a tick the loop missed (a stall)
            # delays the world by a period instead of making its clock jump (no gap in the log)
            k = state["k"]
            state["k"] = k + 1
            tt = k * period
            was = link.fault
            cmd, row = link.step(tt, now, estop)
            _send(bus, log, cmd, now)
            if link.fault is not None and (link.fault != was or k % fault_every == 0):
                _send(bus, log, proto.encode_fault(FAULT_CODES[link.fault], True), now)
            elif was is not None and link.fault is None:
                _send(bus, log, proto.encode_fault(FAULT_CODES[was], False), now)
            log.row(row)
            if k % every == 0:
                _send(bus, log, link.cue(), now)
                if display is not None:
                    display.publish(link.sim, tt, estop)
            if on_tick is not None:
                on_tick(link)
            for name, fields in link.events:
                log.event(name, **fields)
            link.events.clear()
            w = link.sim.world
            ev = w.events
            while state["emitted"] < len(ev):
                e = ev[state["emitted"]]
                log.event(e.name, t_s=e.t_s, **e.fields)
                state["emitted"] += 1
            if k % health_every == 0:
                # a trial whose rows cannot be saved is lost: stop it (torque zero, disable frame);
                # a subject whose display died has lost the E-stop key: the same
                if not log.proc.is_alive():
                    state["aborted"] = "log_writer_died"
                    return STOP
                if display is not None and not display.alive():
                    state["aborted"] = "display_died"
                    return STOP
            if link.fault is not None and tt - link.fault_since >= ABORT_AFTER_S:
                state["aborted"] = link.fault
                return STOP
            if w.done:
                if not back_to_back:
                    return STOP
                if state["between"] == 0:
                    summaries.append(link.sim.summary())
                    log.event("end", t_s=tt, **link.sim.summary())
                state["between"] += 1
                if state["between"] >= between_ticks:
                    state["between"] = 0
                    state["seed"] += 1
                    state["k"] = 0
                    state["emitted"] = 0
                    link.new_trial(TrialSpec(spec.model, spec.situation, state["seed"]))
                    log.event("trial", t_s=0.0, mode="real-time", **link.sim.metadata())
                else:
                    w.phase = Phase.END
            return None

        sched.add_task("control", control, rig.control_rate_hz)
        old = {s: signal.signal(s, lambda *_: sched.request_stop()) for s in (signal.SIGTERM, signal.SIGINT)}
        cpu0 = time.process_time()
        wcpu0 = cpu_seconds(log.proc.pid)
        wall0 = time.perf_counter()
        try:
            result = sched.run(duration_s=seconds)
        finally:
            _disable(bus, proto)
            for s, h in old.items():
                signal.signal(s, h)
        wall = time.perf_counter() - wall0
        cpu = (time.process_time() - cpu0) / wall if wall > 0 else NAN
        wcpu = (cpu_seconds(log.proc.pid) - wcpu0) / wall if wall > 0 else NAN
        if not back_to_back or not summaries:
            summaries.append(link.sim.summary())
        end = dict(link.sim.summary())
        if state["aborted"]:
            end["outcome"] = "aborted"
            end["abort_reason"] = state["aborted"]
        elif result.stop_reason == "request" and not link.sim.world.done:
            end["outcome"] = "interrupted"
        log.event("end", t_s=max(0, state["k"] - 1) * period, frames=link.rx.counts.as_dict(),
                  timing=sched.stats().summary(), log_ring_dropped=log.dropped, **end)
        for line in result.warnings:
            log.event("realtime_warning", t_s=0.0, text=line)
        return LoopReport(result, sched.stats(), link, summaries, state["aborted"], cpu, wall, wcpu)
    except Exception:
        _disable(bus, proto)
        raise
    finally:
        stop_plant(plant)
        if log is not None:
            log.close()
        bus.shutdown()


def run_trial_realtime(cfg: StudyConfig, spec: TrialSpec, out: Path, *, with_plant: bool, quiet: bool,
                       rig_path: Path | None = None, display: str = "auto",
                       record_frames: Path | None = None) -> int:
    from ..cli import print_outcome

    rig_path = Path(rig_path or cfg.files["rig"])
    out = Path(out)
    if (out / "trial.csv").exists():
        raise UserError(f"{out / 'trial.csv'} already exists; logs are never overwritten: choose another --out")
    screen = None
    if display != "off":
        from ..display.loopside import LoopDisplay

        screen = LoopDisplay.start(cfg, record_frames, None if display == "auto" else display)
    t0 = time.perf_counter()
    try:
        rep = run_loop(cfg, spec, rig_path, out, with_plant=with_plant, display=screen)
    finally:
        if screen is not None:
            screen.stop()
    wall = time.perf_counter() - t0
    s = rep.summaries[-1]
    meta = rep.link.sim.metadata()
    if rep.result.stop_reason == "request" and not rep.link.sim.world.done:
        print(f"bbw-sim: interrupted after {rep.stats.ticks_run / cfg.rig.control_rate_hz:.1f} s: torque zeroed, "
              f"disable frame sent; logs kept in {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if rep.aborted:
        when = rep.link.fault_since if rep.aborted in FAULT_CODES else rep.stats.ticks_run * cfg.dt
        raise RigError(f"trial aborted at t={when:.3f} s: {rep.aborted.replace('_', ' ')} "
                       f"(torque zeroed); logs kept in {out}")
    print_outcome(s, meta, out, wall, rep.stats.ticks_scheduled / cfg.rig.control_rate_hz, quiet,
                  extra=f"real time over {cfg.rig.bus.interface}; frames rejected {rep.link.rx.counts.rejected}; "
                        f"{rep.stats.format().splitlines()[0] if rep.stats.format() else ''}")
    return 0
