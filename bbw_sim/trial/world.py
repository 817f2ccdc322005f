"""The PC side's world: brake chain, ABS, wheel, vehicle, lead car and the scenario's events.

One :meth:`VehicleWorld.step` advances eqs. 11-16 by one control tick with the
pedal stroke held.  Pure: the tick time is passed in; events are recorded, not sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ..kernel import kernel
from ..models.brake import BrakeChain, BrakeState, brake_step
from ..models.lead_car import LeadCar, LeadState, lead_step, visual_angle
from ..models.systems import BrakeSystem
from ..models.tyre import Burckhardt
from ..models.vehicle import Cruise, WheelParams, WheelState, drive_torque, step_wheel
from ..phases import Phase

if TYPE_CHECKING:
    from ..config import SimConfig

NAN = math.nan

#: WorldState.outcome (the end event's ``outcome``)
OUTCOME_NONE, OUTCOME_COLLISION, OUTCOME_STOPPED, OUTCOME_TIMEOUT = range(4)
OUTCOMES = {OUTCOME_NONE: None, OUTCOME_COLLISION: "collision", OUTCOME_STOPPED: "stopped", OUTCOME_TIMEOUT: "timeout"}
#: the bits of world_step's event mask, in the order the events happen within a step
EV_ABS_ON, EV_ABS_OFF, EV_LEAD_BRAKE, EV_COLLISION, EV_STOP = 1, 2, 4, 8, 16
PHASE_FOLLOWING, PHASE_BRAKING, PHASE_STOPPED, PHASE_COLLISION = (
    int(Phase.FOLLOWING),
    int(Phase.BRAKING),
    int(Phase.STOPPED),
    int(Phase.COLLISION),
)


@dataclass
class TrialEvent:
    name: str
    t_s: float
    fields: dict[str, Any]


class WorldParams(NamedTuple):
    tyre: Burckhardt
    wheel: WheelParams
    cruise: Cruise
    brakes: BrakeChain
    lead: LeadCar
    stop_speed_m_s: float
    max_t_s: float
    hold_s: float
    dt: float


class WorldState(NamedTuple):
    b: BrakeState
    w: WheelState
    l: LeadState  # noqa: E741
    phase: int
    outcome: int  # OUTCOME_*
    stop_t_s: float  # NaN until stopped
    stop_gap_m: float
    collision_speed_m_s: float
    collision_rel_speed_m_s: float
    peak_stroke_m: float
    done: bool


@kernel
def world_step(p: WorldParams, s: WorldState, stroke_m: float, t: float) -> tuple[WorldState, int, float]:
    """Advance from t to t + dt with the pedal stroke held (eqs. 11-16).  Returns the new state, the
    events of this step (EV_* bits) and the speed at ABS onset or release (for those events)."""
    dt = p.dt
    peak = stroke_m if stroke_m > s.peak_stroke_m else s.peak_stroke_m
    events = 0
    b = brake_step(p.brakes, s.b, stroke_m, s.w.slip, s.w.v_m_s)
    abs_speed = s.w.v_m_s
    if b.abs_active != s.b.abs_active:
        events |= EV_ABS_ON if b.abs_active else EV_ABS_OFF
    drive = drive_torque(p.cruise, s.w.v_m_s, stroke_m)
    w = step_wheel(p.wheel, p.tyre, s.w, b.brake_torque_nm, drive, dt)
    ld = lead_step(p.lead, s.l, t, dt)
    t1 = t + dt
    phase, outcome, done = s.phase, s.outcome, s.done
    stop_t, stop_gap = s.stop_t_s, s.stop_gap_m
    coll_v, coll_rel = s.collision_speed_m_s, s.collision_rel_speed_m_s
    if ld.braking and not s.l.braking:
        events |= EV_LEAD_BRAKE
        phase = PHASE_BRAKING
    if not done:
        gap = ld.x_m - w.x_m
        if gap <= 0.0:
            outcome = OUTCOME_COLLISION
            coll_v = w.v_m_s
            coll_rel = w.v_m_s - ld.v_m_s
            phase = PHASE_COLLISION
            events |= EV_COLLISION
            done = True
        elif math.isnan(stop_t) and ld.braking and w.v_m_s < p.stop_speed_m_s:
            stop_t = t1
            outcome = OUTCOME_STOPPED
            stop_gap = gap
            phase = PHASE_STOPPED
            events |= EV_STOP
        elif not math.isnan(stop_t) and t1 >= stop_t + p.hold_s:
            done = True
        if not done and t1 >= p.max_t_s - 0.5 * dt:
            if outcome == OUTCOME_NONE:
                outcome = OUTCOME_TIMEOUT
            done = True
    return WorldState(b, w, ld, phase, outcome, stop_t, stop_gap, coll_v, coll_rel, peak, done), events, abs_speed


def world_events(p: WorldParams, s: WorldState, mask: int, abs_speed_m_s: float, t: float) -> list[TrialEvent]:
    """The :class:`TrialEvent` records of one :func:`world_step` from t (``s`` the state after it, or any
    later one: what the events name is kept in the state)."""
    out: list[TrialEvent] = []
    t1 = t + p.dt
    if mask & EV_ABS_ON:
        out.append(TrialEvent("abs_on", t1, {"speed_m_s": abs_speed_m_s}))
    if mask & EV_ABS_OFF:
        out.append(TrialEvent("abs_off", t1, {"speed_m_s": abs_speed_m_s}))
    if mask & EV_LEAD_BRAKE:
        out.append(TrialEvent("lead_brake", p.lead.brake_time_s, {"decel_m_s2": p.lead.decel_m_s2}))
    if mask & EV_COLLISION:
        out.append(
            TrialEvent(
                "collision", t1, {"speed_m_s": s.collision_speed_m_s, "relative_speed_m_s": s.collision_rel_speed_m_s}
            )
        )
    if mask & EV_STOP:
        out.append(TrialEvent("stop", t1, {"gap_m": s.stop_gap_m}))
    return out


class VehicleWorld:
    """Brake chain, ABS, wheel, vehicle, lead car and the scenario's events (eqs. 11-16)."""

    def __init__(self, cfg: SimConfig, system: BrakeSystem, situation: str, rng: np.random.Generator) -> None:
        sc = cfg.scenario
        sit = sc.situations[situation]
        v = cfg.vehicle
        self.road = sit.road
        self.road_wet_icy = v.surfaces[sit.road].wet_icy
        tyre = Burckhardt.from_config(v.surfaces[sit.road])
        lo, hi = sc.lead_brake_time_s
        brake_t = float(rng.uniform(lo, hi)) if hi > lo else lo
        lead = LeadCar.make(
            v.lead_car.width_m,
            brake_t,
            sc.behaviours[sit.lead].decel_m_s2,
            v.lead_car.road_use_fraction,
            tyre.mu_peak,
            v.gravity_m_s2,
        )
        self.p = WorldParams(
            tyre,
            WheelParams.from_config(v),
            Cruise.from_config(v),
            BrakeChain.from_config(cfg.brake, cfg.dt, system.abs_enabled),
            lead,
            float(v.stop_speed_m_s),
            float(sc.max_trial_s),
            float(sc.stopped_hold_s),
            float(cfg.dt),
        )
        self.initial_gap_m = sc.headway_s * sc.initial_speed_m_s
        self.s = WorldState(
            BrakeState(),
            WheelState.rolling(sc.initial_speed_m_s, self.p.wheel.radius_m),
            LeadState(self.initial_gap_m, sc.initial_speed_m_s),
            PHASE_FOLLOWING,
            OUTCOME_NONE,
            NAN,
            NAN,
            NAN,
            NAN,
            0.0,
            False,
        )
        self.events: list[TrialEvent] = []

    # the parts, for callers that read them
    tyre = property(lambda self: self.p.tyre)
    wheel = property(lambda self: self.p.wheel)
    cruise = property(lambda self: self.p.cruise)
    brakes = property(lambda self: self.p.brakes)
    lead = property(lambda self: self.p.lead)
    b = property(lambda self: self.s.b)
    w = property(lambda self: self.s.w)
    l = property(lambda self: self.s.l)  # noqa: E741
    done = property(lambda self: self.s.done)
    stop_gap_m = property(lambda self: self.s.stop_gap_m)
    collision_speed_m_s = property(lambda self: self.s.collision_speed_m_s)
    collision_rel_speed_m_s = property(lambda self: self.s.collision_rel_speed_m_s)
    peak_stroke_m = property(lambda self: self.s.peak_stroke_m)

    @property
    def phase(self) -> Phase:
        return Phase(self.s.phase)

    @property
    def outcome(self) -> str | None:
        return OUTCOMES[self.s.outcome]

    @property
    def stop_t(self) -> float | None:
        return None if math.isnan(self.s.stop_t_s) else self.s.stop_t_s

    @property
    def gap_m(self) -> float:
        return self.s.l.x_m - self.s.w.x_m

    @property
    def visual_angle_rad(self) -> float:
        return visual_angle(self.p.lead.width_m, self.gap_m)

    def step(self, stroke_m: float, t: float) -> None:
        """Advance from t to t + dt with the pedal stroke held."""
        self.s, mask, abs_speed = world_step(self.p, self.s, stroke_m, t)
        if mask:
            self.events.extend(world_events(self.p, self.s, mask, abs_speed, t))
