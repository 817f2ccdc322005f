"""The PC side's world: brake chain, ABS, wheel, vehicle, lead car and the scenario's events.

One :meth:`VehicleWorld.step` advances eqs. 11-16 by one control tick with the
pedal stroke held.  Pure: the tick time is passed in; events are recorded, not sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..models.brake import BrakeChain, BrakeState
from ..models.lead_car import LeadCar, LeadState, visual_angle
from ..models.systems import BrakeSystem
from ..models.tyre import Burckhardt
from ..models.vehicle import Cruise, WheelParams, WheelState, step_wheel
from ..phases import Phase

if TYPE_CHECKING:
    from .settings import SimConfig

NAN = math.nan


@dataclass
class TrialEvent:
    name: str
    t_s: float
    fields: dict[str, Any]


class VehicleWorld:
    """Brake chain, ABS, wheel, vehicle, lead car and the scenario's events (eqs. 11-16)."""

    def __init__(self, cfg: "SimConfig", system: BrakeSystem, situation: str, rng: np.random.Generator) -> None:
        sc = cfg.scenario
        sit = sc.situations[situation]
        v = cfg.vehicle
        self.road = sit.road
        self.road_wet_icy = v.surfaces[sit.road].wet_icy
        self.tyre = Burckhardt.from_config(v.surfaces[sit.road])
        self.wheel = WheelParams.from_config(v)
        self.cruise = Cruise.from_config(v)
        self.brakes = BrakeChain.from_config(cfg.brake, cfg.dt, system.abs_enabled)
        lo, hi = sc.lead_brake_time_s
        brake_t = float(rng.uniform(lo, hi)) if hi > lo else lo
        self.lead = LeadCar.make(v.lead_car.width_m, brake_t, sc.behaviours[sit.lead].decel_m_s2,
                                 v.lead_car.road_use_fraction, self.tyre.mu_peak, v.gravity_m_s2)
        self.stop_speed = v.stop_speed_m_s
        self.max_t = sc.max_trial_s
        self.hold_s = sc.stopped_hold_s
        self.initial_gap_m = sc.headway_s * sc.initial_speed_m_s
        self.dt = cfg.dt
        # state
        self.b = BrakeState()
        self.w = WheelState.rolling(sc.initial_speed_m_s, self.wheel.radius_m)
        self.l = LeadState(self.initial_gap_m, sc.initial_speed_m_s)
        self.phase = Phase.FOLLOWING
        self.events: list[TrialEvent] = []
        self.outcome: str | None = None
        self.stop_t: float | None = None
        self.stop_gap_m = NAN
        self.collision_speed_m_s = NAN
        self.collision_rel_speed_m_s = NAN
        self.peak_stroke_m = 0.0
        self.done = False

    @property
    def gap_m(self) -> float:
        return self.l.x_m - self.w.x_m

    @property
    def visual_angle_rad(self) -> float:
        return visual_angle(self.lead.width_m, self.gap_m)

    def _event(self, name: str, t: float, **fields: Any) -> None:
        self.events.append(TrialEvent(name, t, fields))

    def step(self, stroke_m: float, t: float) -> None:
        """Advance from t to t + dt with the pedal stroke held."""
        dt = self.dt
        if stroke_m > self.peak_stroke_m:
            self.peak_stroke_m = stroke_m
        was_active = self.b.abs_active
        self.b = self.brakes.step(self.b, stroke_m, self.w.slip, self.w.v_m_s)
        if self.b.abs_active != was_active:
            self._event("abs_on" if self.b.abs_active else "abs_off", t + dt, speed_m_s=self.w.v_m_s)
        drive = self.cruise.drive_torque(self.w.v_m_s, stroke_m)
        self.w = step_wheel(self.wheel, self.tyre, self.w, self.b.brake_torque_nm, drive, dt)
        was_braking = self.l.braking
        self.l = self.lead.step(self.l, t, dt)
        t1 = t + dt
        if self.l.braking and not was_braking:
            self._event("lead_brake", self.lead.brake_time_s, decel_m_s2=self.lead.decel_m_s2)
            self.phase = Phase.BRAKING
        if self.done:
            return
        gap = self.gap_m
        if gap <= 0.0:
            self.outcome = "collision"
            self.collision_speed_m_s = self.w.v_m_s
            self.collision_rel_speed_m_s = self.w.v_m_s - self.l.v_m_s
            self.phase = Phase.COLLISION
            self._event("collision", t1, speed_m_s=self.w.v_m_s, relative_speed_m_s=self.collision_rel_speed_m_s)
            self.done = True
        elif self.stop_t is None and self.l.braking and self.w.v_m_s < self.stop_speed:
            self.stop_t = t1
            self.outcome = "stopped"
            self.stop_gap_m = gap
            self.phase = Phase.STOPPED
            self._event("stop", t1, gap_m=gap)
        elif self.stop_t is not None and t1 >= self.stop_t + self.hold_s:
            self.done = True
        if not self.done and t1 >= self.max_t - 0.5 * dt:
            self.outcome = self.outcome or "timeout"
            self.done = True
