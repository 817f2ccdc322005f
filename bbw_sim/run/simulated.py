"""Simulated time: the core and the virtual rig's core in one process, as fast as possible.

Tick k at t = k dt: every ``display_every`` ticks the driver looks at the
display; the simulator reads the stroke, commands torque and steps the world;
the plant steps with that torque to t + dt.  Deterministic for a given seed:
the same spec gives byte-identical logs.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..models.driver import Mode
from ..models.population import draw_driver
from ..trial import COLUMNS, EXACT_COLUMNS, LogRow, PlantCore, SimConfig, SimCore, TrialEvent, TrialSpec


@dataclass
class TrialResult:
    metadata: dict[str, Any]
    summary: dict[str, Any]
    events: list[TrialEvent]
    rows: int
    duration_s: float


def run_trial(cfg: SimConfig, spec: TrialSpec, on_row: Callable[[LogRow], None] | None = None,
              on_event: Callable[[TrialEvent], None] | None = None,
              on_display: Callable[[SimCore, float], None] | None = None) -> TrialResult:
    """One trial with the simulated driver in simulated time (as fast as possible)."""
    sim = SimCore(cfg, spec)
    plant = PlantCore(cfg, spec)
    dt = cfg.dt
    every = cfg.display_every
    n_max = int(math.ceil(cfg.scenario.max_trial_s / dt)) + 1
    stroke = plant.state.pedal_m
    applied = 0.0  # N*m, the torque the plant applied during the last period (the log's torque_applied_nm)
    emitted = 0
    k = 0
    for k in range(n_max):
        t = k * dt
        if k % every == 0:
            angle, speed, _ = sim.cue()
            plant.see(t, angle, speed)
            if on_display is not None:
                on_display(sim, t)
        row = sim.tick(t, stroke, True, plant.state.contact_force_n, plant.x0_m, 0.0, applied)
        if on_row is not None:
            on_row(row)
        applied = sim.torque_nm
        stroke = plant.tick(t, applied, dt)
        ev = sim.world.events
        while emitted < len(ev):
            if on_event is not None:
                on_event(ev[emitted])
            emitted += 1
        if sim.world.done:
            break
    drv = plant.driver
    return TrialResult(sim.metadata(), sim.summary() | {"driver_reaction_time_s": drv.reaction_time_s,
                                                        "driver_mode": Mode(drv.mode).name,
                                                        "driver_act_t_s": drv.t_act_s,
                                                        "driver_emergency_t_s": drv.t_emergency_s},
                       list(sim.world.events), k + 1, (k + 1) * dt)


@dataclass
class LoggedTrial:
    result: TrialResult
    out: Path
    wall_s: float


def run_logged_trial(cfg: SimConfig, spec: TrialSpec, out: Path, record_frames: Path | None = None) -> LoggedTrial:
    """``bbw-sim trial`` in simulated time: run one trial and write trial.csv and trial.jsonl in ``out``,
    then the completion marker trial.complete.json.

    Refused (one line) when the file system of ``out`` has too little room for a trial's logs.  A write
    that fails (a full disk, an I/O error) is one :class:`~bbw_sim.errors.UserError` line: the rows
    written so far stay readable (``read_rows`` drops a torn last row and says so), an ``end`` event
    (outcome ``aborted``, ``abort_reason`` ``disk_full`` or ``log_write_failed``) is tried, and the
    trial gets no completion marker."""
    from ..errors import UserError
    from ..io.diskspace import check_free_space, trial_bytes_estimate
    from ..io.triallog import LOG_FORMAT, LogWriteError, TrialLogWriter

    check_free_space(out, trial_bytes_estimate(COLUMNS, cfg.control_rate_hz, cfg.scenario.max_trial_s))
    on_display = None
    if record_frames is not None:
        from ..display.loopside import snapshot_of
        from ..display.record import FrameRecorder

        recorder = FrameRecorder(record_frames, cfg.vehicle.lead_car.width_m)
        on_display = lambda sim, t: recorder.add(snapshot_of(sim, t, False))  # noqa: E731
    t0 = time.perf_counter()
    log = TrialLogWriter(out, columns=COLUMNS, exact=EXACT_COLUMNS)
    running = True
    try:
        log.event("trial", t_s=0.0, mode="simulated-time", log_format=LOG_FORMAT, **SimCore(cfg, spec).metadata(),
                  simulated_driver=draw_driver(cfg.driver, spec.driver).as_dict())
        result = run_trial(cfg, spec, on_row=log.row,
                           on_event=lambda e: log.event(e.name, t_s=e.t_s, **e.fields), on_display=on_display)
        log.event("end", t_s=result.duration_s, **result.summary)
        running = False
        log.close()
    except LogWriteError as exc:
        if running:
            log.try_event("end", t_s=round(max(0, log.rows - 1) * cfg.dt, 9), outcome="aborted",
                          abort_reason="disk_full" if exc.disk_full else "log_write_failed", error=str(exc))
        log.close_incomplete()
        if running:
            raise UserError(f"{exc}: trial aborted; the rows written so far are kept in {log.csv_path}") from None
        raise UserError(f"{exc}: the trial ran, but its logs could not be completed (no completion marker); "
                        f"what was written is kept in {log.folder}") from None
    except BaseException:
        log.close_incomplete()
        raise
    return LoggedTrial(result, Path(out), time.perf_counter() - t0)
