"""A whole trial in simulated time as one compiled call: the study's (and ``bbw-sim trial``'s) fast path.

:func:`trial_loop` is :func:`bbw_sim.run.simulated.run_trial`'s loop written as a kernel: tick k
at t = k dt, the driver looking at the display every ``display_every`` ticks, the simulator's
:func:`~.core.sim_tick`, the plant's :func:`~.plant.plant_tick`.  It calls the very kernels
:class:`~.core.SimCore` and :class:`~.plant.PlantCore` call tick by tick, compiled
(:func:`bbw_sim.kernel.compiled`), and writes the log rows into one array and the world's
events into another; :func:`run_compiled` hands the states back to the Python objects, so a
trial's summary, metadata and events come from the same code as in a tick-by-tick run.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..kernel import compiled, kernel
from ..models.driver import driver_perceive
from ..models.impedance import ControllerParams, ControllerState
from ..models.lead_car import visual_angle
from .core import sim_tick
from .plant import plant_tick
from .row import COLUMNS
from .world import WorldParams, WorldState, world_events

if TYPE_CHECKING:
    from ..models.driver import DriverParams
    from ..models.pedal_plant import PedalPlant, PlantState
    from .core import SimCore
    from .plant import PlantCore

#: columns of the event array: tick index, the world_step event mask, the speed at an ABS event
EVENT_TICK, EVENT_MASK, EVENT_ABS_SPEED = range(3)
N_COLUMNS = len(COLUMNS)


@kernel
def trial_loop(cp: ControllerParams, wp: WorldParams, cs: ControllerState, ws: WorldState, road_wet_icy: bool,
               plant: "PedalPlant", ps: "PlantState", x0: float, dp: "DriverParams", ds: np.ndarray,
               hist: np.ndarray, lead: np.ndarray, subs: np.ndarray, dt: float, display_every: int,
               rows: np.ndarray, events: np.ndarray) -> tuple:
    """Run ticks until the world is done or ``rows`` is full; returns (ticks, events, and the final
    controller, world and plant states, and the last CNS command).  The driver's arrays are
    changed in place."""
    stroke = ps.pedal_m
    applied = 0.0  # N*m, the torque the plant applied during the last period (the log's torque_applied_nm)
    n_events = 0
    k = 0
    for k in range(rows.shape[0]):
        t = k * dt
        if k % display_every == 0:
            gap = ws.l.x_m - ws.w.x_m
            driver_perceive(dp, ds, hist, lead, subs, t, visual_angle(wp.lead.width_m, gap), ws.w.v_m_s)
        cs, row, ws, mask, abs_speed = sim_tick(cp, wp, cs, ws, road_wet_icy, t, stroke, True, ps.contact_force_n,
                                                x0, 0.0, applied, math.nan)
        _store(rows, k, row)  # N_COLUMNS values
        if mask != 0 and n_events < events.shape[0]:
            events[n_events, EVENT_TICK] = k
            events[n_events, EVENT_MASK] = mask
            events[n_events, EVENT_ABS_SPEED] = abs_speed
            n_events += 1
        applied = cs.torque_nm
        ps, x0 = plant_tick(plant, ps, ds, subs, t, applied, dt)
        stroke = ps.pedal_m
        if ws.done:
            break
    return k + 1, n_events, cs, ws, ps, x0


@kernel
def _store(rows: np.ndarray, k: int, r: tuple) -> None:
    """Row ``k`` of ``rows`` from a :class:`~.row.LogRow` tuple of mixed types, one column a line: numba's
    ``literal_unroll`` over the tuple cost 0.4 us a tick, half the compiled trial (measured).  A column
    left out would leave np.empty's garbage, which tests/test_kernel.py would see."""
    rows[k, 0] = r[0]
    rows[k, 1] = r[1]
    rows[k, 2] = r[2]
    rows[k, 3] = r[3]
    rows[k, 4] = r[4]
    rows[k, 5] = r[5]
    rows[k, 6] = r[6]
    rows[k, 7] = r[7]
    rows[k, 8] = r[8]
    rows[k, 9] = r[9]
    rows[k, 10] = r[10]
    rows[k, 11] = r[11]
    rows[k, 12] = r[12]
    rows[k, 13] = r[13]
    rows[k, 14] = r[14]
    rows[k, 15] = r[15]
    rows[k, 16] = r[16]
    rows[k, 17] = r[17]
    rows[k, 18] = r[18]
    rows[k, 19] = r[19]
    rows[k, 20] = r[20]
    rows[k, 21] = r[21]
    rows[k, 22] = r[22]
    rows[k, 23] = r[23]
    rows[k, 24] = r[24]
    rows[k, 25] = r[25]


#: events a trial can have at most per tick (one mask per tick) are stored; this bounds the array
MAX_EVENTS = 1024


def run_compiled(sim: "SimCore", plant: "PlantCore", n_max: int) -> np.ndarray:
    """Run ``sim`` and ``plant`` (fresh, at t = 0) through a whole trial in one compiled call.
    Returns the rows (ticks x columns, float64); ``sim.world``, ``sim.cs``, ``plant.state`` and
    ``plant.driver`` are left as a tick-by-tick run leaves them, with the world's events."""
    loop = compiled_loop()
    d = plant.driver
    rows = np.empty((n_max, N_COLUMNS))
    events = np.zeros((MAX_EVENTS, 3))
    w = sim.world
    # the driver's tables are lists for plain Python; the compiled loop takes (and changes) arrays
    ds, hist, lead, subs = (np.array(a, dtype=float) for a in (d.s, d.hist, d.lead, d.subs))
    n, n_ev, cs, ws, ps, x0 = loop(sim.controller.params, w.p, sim.cs, w.s, w.road_wet_icy, plant.plant,
                                   plant.state, plant.x0_m, d.p, ds, hist, lead, subs, sim.cfg.dt,
                                   sim.cfg.display_every, rows, events)
    d.s, d.hist, d.lead, d.subs = ds.tolist(), hist.tolist(), lead.tolist(), subs.tolist()
    if n_ev >= MAX_EVENTS:
        raise RuntimeError(f"a trial logged more than {MAX_EVENTS} world events; raise fastloop.MAX_EVENTS")
    sim.cs, w.s, plant.state, plant.x0_m = cs, ws, ps, float(x0)
    sim.torque_nm = cs.torque_nm
    dt = sim.cfg.dt
    for tick, mask, abs_speed in events[:n_ev]:
        w.events.extend(world_events(w.p, ws, int(mask), float(abs_speed), int(tick) * dt))
    return rows[:n]


_LOOP = None


def compiled_loop():
    """:func:`trial_loop` compiled (made once per process; numba caches the machine code on disk)."""
    global _LOOP
    if _LOOP is None:
        _LOOP = compiled(trial_loop)
    return _LOOP
