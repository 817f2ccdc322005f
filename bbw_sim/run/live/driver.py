"""The live driver: the core in real time over CAN, against a rig or the virtual plant process.

:class:`LiveDriver` owns the bus, the log writer, the scheduler and (with
``with_plant``) the plant process, and runs any number of trials with
:meth:`LiveDriver.run` -- ``bbw-sim trial --rig`` runs one, the bench and the
sessions run many.  Each control tick (ros2_control style: read -> update ->
write) is one of three explicit steps, chosen by the driver's state:

  arm     enable=0 until the rig has been healthy (fresh PedalState, no fault)
          for ``ARM_S``; then the trial starts;
  tick    read the bus (:class:`~.link.SimulatorLink` decides whether the link
          is healthy), :meth:`bbw_sim.trial.SimCore.tick`, write the
          MotorCommand, every ``display_every`` ticks the VisualCue and the
          display snapshot, log the row;
  pause   (the display's P key) motor off, the world and the trial clock frozen.

:meth:`LiveDriver.abort` stops the run with a reason (a fault lasting
``ABORT_AFTER_S``, a dead log writer or display).  Logging never happens in the
loop: rows and frames go into shared-memory rings that a writer process drains
(:mod:`bbw_sim.io.rtlog`), one folder per trial.  Every exit path -- the end of
the run, Ctrl-C, SIGTERM, an exception, a bus error -- sends the disable frame first.
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from ...display.channels import EventKind
from ...errors import RigError
from ...io.rtlog import RealtimeLog
from ...phases import Phase
from ...rig.bus import drain, load_protocol, open_bus
from ...rig.protocol import FaultCode, PedalState
from ...rt import DEFAULT_FIFO_PRIORITY, STOP, MonotonicClock, RateScheduler, RealtimeOptions
from ...rt.procstat import cpu_seconds
from ...trial import COLUMNS, SimConfig, TrialSpec
from .link import FAULT_CODES, SimulatorLink
from .phaselock import PhaseLock
from .plantproc import start_plant, stop_plant

NAN = math.nan
ABORT_AFTER_S = 1.0  # s, a rig fault lasting this long aborts the trial (torque is zero from the first 5 ms)
CONNECT_TIMEOUT_S = 10.0  # s, to wait for the first PedalState (a plant process needs a moment to start)
CONNECT_POLL_S = 0.001  # s, disable frames are sent at this period while waiting
DISABLE_REPEATS = 3  # the disable frame is sent this many times on the way out
HEALTH_CHECK_S = 0.1  # s, how often the loop checks that the log writer and the display are alive
MESSAGE_PAUSED = 3  # display.yaml messages: the pause banner
FRAMES_FILE = "trial.blf"  # raw CAN frames (python-can BLF; can.LogReader reads it)
ARM_S = 0.3  # s the link must be healthy (fresh PedalState, no fault) before a trial starts: the phase lock settles


def send_disable(bus: Any, proto: Any) -> None:
    """hw/README.md, simulator rule 5: the disable frame first, then SimFault shutdown."""
    try:
        for _ in range(DISABLE_REPEATS):
            bus.send(proto.disable_frame())
        bus.send(proto.encode_fault(FaultCode.SHUTDOWN, True))
    except Exception:  # noqa: BLE001 - the bus may be the thing that failed; the rig's watchdog covers it
        return


@dataclass
class TrialRecord:
    """One trial of a live run: where it was logged and how it ended."""

    spec: TrialSpec
    folder: Path
    summary: dict[str, Any] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)
    outcome: str = "not_started"  # stopped / collision / timeout, or interrupted / aborted / not_started


@dataclass
class LiveReport:
    trials: list[TrialRecord]
    result: Any  # the scheduler's RunResult
    stats: Any  # TimingStats
    link: SimulatorLink
    aborted: str | None
    abort_t_s: float
    interrupted: bool
    cpu_fraction: float
    wall_s: float
    writer_cpu_fraction: float

    @property
    def summaries(self) -> list[dict]:
        return [t.summary for t in self.trials if t.outcome != "not_started"]


class LiveDriver:
    """Real time over CAN.  ``display`` is a :class:`bbw_sim.display.loopside.LoopDisplay` (or any
    object with ``estop``, ``events.poll()``, ``publish`` and ``alive``), or None."""

    def __init__(self, cfg: SimConfig, *, with_plant: bool = False, display: Any = None, fifo: bool = True,
                 on_tick: Callable[[SimulatorLink], None] | None = None, plant_stats: Path | None = None) -> None:
        if cfg.rig is None:
            raise RigError("real time needs a rig config (--rig CONFIG)")
        self.cfg = cfg
        self.with_plant = with_plant
        self.display = display
        self.fifo = fifo
        self.on_tick = on_tick
        self.plant_stats = plant_stats
        rate = cfg.control_rate_hz
        self.period = 1.0 / rate
        self.every = cfg.display_every
        self.arm_ticks = max(1, int(round(ARM_S * rate)))
        self.health_every = max(1, int(round(HEALTH_CHECK_S * rate)))
        self.estop_flag = getattr(display, "estop", None)
        self.where = f"{cfg.rig.bus.interface}:{cfg.rig.bus.channel}"

    # ------------------------------------------------------------------ the run
    def run(self, specs: Iterable[TrialSpec], folder_of: Callable[[int, TrialSpec], Path],
            seconds: float | None = None) -> LiveReport:
        """Run ``specs`` one after the other (each armed first), trial i logged in ``folder_of(i, spec)``;
        stop after ``seconds`` if given, on a fault that lasts, or on SIGINT/SIGTERM."""
        cfg, rig = self.cfg, self.cfg.rig
        assert rig is not None
        self._specs: Iterator[TrialSpec] = iter(specs)
        first = next(self._specs, None)
        if first is None:
            raise ValueError("no trial to run")
        self._folder_of = folder_of
        self.proto = proto = load_protocol(cfg)
        self.bus = bus = open_bus(rig, source=cfg.files.get("rig"), receive_ids=proto.receiver().frame_ids)
        self.link = SimulatorLink(cfg, first, proto)
        self.clock = MonotonicClock()
        self.sched = RateScheduler(self.clock, cfg.control_rate_hz,
                                   realtime=RealtimeOptions(fifo_priority=DEFAULT_FIFO_PRIORITY if self.fifo else None,
                                                            cpus=None if rig.loop_cpu is None
                                                            else frozenset({rig.loop_cpu}),
                                                            lock_memory=rig.lock_memory))
        self.lock = PhaseLock(self.period)
        self.fault_every = max(1, int(round(proto.period_s("SimFault") * cfg.control_rate_hz)))
        self.trials: list[TrialRecord] = []
        self.aborted: str | None = None
        self.abort_t_s = NAN
        self.paused = False
        plant = None
        self.log: RealtimeLog | None = None
        try:
            self.log = RealtimeLog(folder_of(0, first), COLUMNS, frames_file=FRAMES_FILE,
                                   rate_hz=cfg.control_rate_hz)
            self._begin(first, new_folder=False)
            if self.with_plant:
                plant = start_plant(cfg, first, self.plant_stats)
            self._wait_for_rig(CONNECT_TIMEOUT_S, plant)
            self.sched.add_task("control", self._control, cfg.control_rate_hz)
            stop_signals = (signal.SIGTERM, signal.SIGINT)
            old = {s: signal.signal(s, lambda *_: self.sched.request_stop()) for s in stop_signals}
            cpu0 = time.process_time()
            wcpu0 = cpu_seconds(self.log.proc.pid)
            wall0 = time.perf_counter()
            try:
                result = self.sched.run(duration_s=seconds)
            finally:
                send_disable(bus, proto)
                for s, h in old.items():
                    signal.signal(s, h)
            wall = time.perf_counter() - wall0
            cpu = (time.process_time() - cpu0) / wall if wall > 0 else NAN
            wcpu = (cpu_seconds(self.log.proc.pid) - wcpu0) / wall if wall > 0 else NAN
            interrupted = result.stop_reason == "request" and self.aborted is None \
                and not (self.state == "tick" and self.link.sim.world.done)
            self._finish_current(result, interrupted)
            for line in result.warnings:
                self.log.event("realtime_warning", t_s=0.0, text=line)
            return LiveReport(self.trials, result, self.sched.stats(), self.link, self.aborted, self.abort_t_s,
                              interrupted, cpu, wall, wcpu)
        except Exception:
            send_disable(bus, proto)
            raise
        finally:
            stop_plant(plant)
            if self.log is not None:
                self.log.close()
            bus.shutdown()

    # ------------------------------------------------------------------ trial boundaries
    def _begin(self, spec: TrialSpec, new_folder: bool) -> None:
        """Start arming trial ``spec``: its folder, its core, its ``trial`` event."""
        assert self.log is not None
        folder = self._folder_of(len(self.trials), spec)
        if new_folder:
            if not self.log.next_trial(folder):
                self.abort("log_ring_full")
            self.link.new_trial(spec)
        rec = TrialRecord(spec, Path(folder), metadata=self.link.sim.metadata())
        self.trials.append(rec)
        self.log.event("trial", t_s=0.0, mode="real-time", rig=self.cfg.rig.name, bus=self.where,
                       dbc_sha256=self.proto.sha256, **rec.metadata)
        self.state = "arm"
        self.armed_ticks = 0
        self.k = 0  # ticks the world has stepped in this trial
        self.k_arm = 0
        self.k_all = 0
        self.emitted = 0

    def _end_event(self, outcome: str | None, t_s: float, final: Any = None) -> None:
        """The trial's ``end`` event: the world's summary, ``outcome`` overriding the world's own."""
        assert self.log is not None
        rec = self.trials[-1]
        end = dict(self.link.sim.summary())
        if outcome is not None:
            end["outcome"] = outcome
        if self.aborted:
            end["abort_reason"] = self.aborted
        rec.summary = end
        rec.outcome = end["outcome"] or "interrupted"
        extra: dict[str, Any] = {"frames": self.link.rx.counts.as_dict(), "log_ring_dropped": self.log.dropped}
        if final is not None:
            extra["timing"] = self.sched.stats().summary()
        self.log.event("end", t_s=t_s, **extra, **end)

    def _finish_current(self, result: Any, interrupted: bool) -> None:
        """Close the trial the run stopped in (complete, aborted, interrupted or never started)."""
        t_s = max(0, self.k - 1) * self.period
        if self.state == "arm":
            outcome = "aborted" if self.aborted else "not_started"
        elif self.aborted:
            outcome = "aborted"
        elif interrupted:
            outcome = "interrupted"
        else:
            outcome = None  # the world's own outcome
        self._end_event(outcome, 0.0 if self.state == "arm" else t_s, final=result)

    # ------------------------------------------------------------------ the three steps
    def abort(self, reason: str, t_s: float | None = None) -> object:
        """Stop the run: torque zero (the exit path sends the disable frame), the trial marked aborted."""
        self.aborted = reason
        self.abort_t_s = self.k * self.period if t_s is None else t_s
        return STOP

    def pause(self) -> None:
        """Toggle pause: motor off, the world and the trial clock frozen (display's P key)."""
        assert self.log is not None
        self.paused = not self.paused
        self.log.event("pause" if self.paused else "resume", t_s=self.k * self.period)

    def arm(self, t: float, now: float) -> object:
        """enable=0 until the rig has been healthy for ARM_S; then the trial starts."""
        link = self.link
        last = link.last
        healthy = last is not None and now - link.last_t <= link.watchdog_s and not last.fault \
            and not link.rig_fault
        self.armed_ticks = self.armed_ticks + 1 if healthy else 0
        self._send(self.proto.disable_frame(), now)
        if self.k_arm % self.every == 0:
            self._send(self.proto.encode_visual_cue(0.0, 0.0, Phase.IDLE), now)
        self.k_arm += 1
        if self.armed_ticks >= self.arm_ticks:
            self.state = "tick"
            self.trials[-1].outcome = "running"
        elif self.k_arm * self.period > CONNECT_TIMEOUT_S:
            return self.abort("rig_not_healthy", 0.0)
        return None

    def tick(self, now: float) -> object:
        """One trial tick: link decision + core, MotorCommand, cue, display, log, health."""
        link, proto, log = self.link, self.proto, self.log
        assert log is not None
        estop = self.estop_flag.is_set() if self.estop_flag is not None else False
        display = self.display
        if display is not None and self.k_all % self.every == 0:
            for ev in display.events.poll():
                if ev.kind == EventKind.PAUSE:
                    self.pause()
        self.k_all += 1
        if self.paused:
            self._send(proto.disable_frame(), now)
            if self.k_all % self.every == 0:
                display.publish(link.sim, self.k * self.period, estop, message=MESSAGE_PAUSED)
            return None
        # trial time counts the ticks the world has stepped: a tick the loop missed (a stall)
        # delays the world by a period instead of making its clock jump (no gap in the log)
        k = self.k
        self.k = k + 1
        tt = k * self.period
        was = link.fault
        cmd, row = link.step(tt, now, estop)
        self._send(cmd, now)
        if link.fault is not None and (link.fault != was or k % self.fault_every == 0):
            self._send(proto.encode_fault(FAULT_CODES[link.fault], True), now)
        elif was is not None and link.fault is None:
            self._send(proto.encode_fault(FAULT_CODES[was], False), now)
        log.row(row)
        if k % self.every == 0:
            self._send(link.cue(), now)
            if display is not None:
                display.publish(link.sim, tt, estop)
        if self.on_tick is not None:
            self.on_tick(link)
        for name, fields in link.events:
            log.event(name, **fields)
        link.events.clear()
        w = link.sim.world
        ev = w.events
        while self.emitted < len(ev):
            e = ev[self.emitted]
            log.event(e.name, t_s=e.t_s, **e.fields)
            self.emitted += 1
        if k % self.health_every == 0:
            # a trial whose rows cannot be saved is lost: stop it (torque zero, disable frame);
            # a subject whose display died has lost the E-stop key: the same
            if not log.proc.is_alive():
                return self.abort("log_writer_died", tt)
            if display is not None and not display.alive():
                return self.abort("display_died", tt)
        if link.fault is not None and tt - link.fault_since >= ABORT_AFTER_S:
            return self.abort(link.fault, link.fault_since)
        if w.done:
            nxt = next(self._specs, None)
            if nxt is None:
                return STOP
            self._end_event(None, tt)
            self._begin(nxt, new_folder=True)
            if self.aborted:
                return STOP
        return None

    # ------------------------------------------------------------------ plumbing
    def _control(self, t: float) -> object:
        now = self.clock.now()
        link, log = self.link, self.log
        assert log is not None
        own = link.own_ids
        for msg in drain(self.bus):
            if msg.arbitration_id not in own:
                log.frame(now, msg, received=True)
            link.receive(msg, now)
        shift = self.lock.update(time.time() - link.last_rx_stamp)
        if shift:
            self.sched.shift_phase(shift)
        if self.state == "arm":
            return self.arm(t, now)
        return self.tick(now)

    def _send(self, msg: Any, now: float) -> None:
        self.bus.send(msg)
        assert self.log is not None
        self.log.frame(now, msg, received=False)

    def _wait_for_rig(self, timeout_s: float, plant: Any) -> None:
        """Send disable frames until the rig's first valid PedalState arrives."""
        clock, bus, link, proto = self.clock, self.bus, self.link, self.proto
        t_end = clock.now() + timeout_s
        while clock.now() < t_end:
            if plant is not None and plant.poll() is not None:
                raise RigError(f"the plant process exited with status {plant.returncode} before answering "
                               f"on {self.where}")
            bus.send(proto.disable_frame())
            for msg in drain(bus):
                if type(link.receive(msg, clock.now())) is PedalState:
                    return
            time.sleep(CONNECT_POLL_S)
        raise RigError(f"no PedalState from the rig on {self.where} within {timeout_s:.0f} s: is it powered, "
                       f"connected and on the same bitrate? (hw/README.md)")
