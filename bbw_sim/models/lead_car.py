"""The lead car (sec. 4.3): cruises, then at a random time brakes to a stop.

Its deceleration is the situation's (gentle or emergency), limited by the road:
at most ``road_use_fraction * mu_peak * g`` (the lead car has ABS).  The
subject sees it only through its visual angle 2 atan(w / (2 d)) (sec. 4.1).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..kernel import kernel


class LeadState(NamedTuple):
    x_m: float
    v_m_s: float
    braking: bool = False


class LeadCar(NamedTuple):
    width_m: float
    brake_time_s: float
    decel_m_s2: float  # already limited by the road

    @classmethod
    def make(
        cls,
        width_m: float,
        brake_time_s: float,
        nominal_decel_m_s2: float,
        road_use_fraction: float,
        mu_peak: float,
        gravity_m_s2: float,
    ) -> LeadCar:
        return cls(width_m, brake_time_s, min(nominal_decel_m_s2, road_use_fraction * mu_peak * gravity_m_s2))

    def step(self, s: LeadState, t: float, dt: float) -> LeadState:
        """Advance from time t to t + dt (exact for constant deceleration within the tick)."""
        return lead_step(self, s, t, dt)


@kernel
def lead_step(c: LeadCar, s: LeadState, t: float, dt: float) -> LeadState:
    """Advance from time t to t + dt (exact for constant deceleration within the tick)."""
    if t + dt <= c.brake_time_s or s.v_m_s <= 0.0:
        return LeadState(s.x_m + s.v_m_s * dt, s.v_m_s, s.braking)
    h0 = max(0.0, c.brake_time_s - t)  # cruising part of this tick
    x = s.x_m + s.v_m_s * h0
    h = dt - h0
    v = s.v_m_s
    t_stop = v / c.decel_m_s2
    if h >= t_stop:
        return LeadState(x + 0.5 * v * t_stop, 0.0, True)
    return LeadState(x + v * h - 0.5 * c.decel_m_s2 * h * h, v - c.decel_m_s2 * h, True)


@kernel
def visual_angle(width_m: float, gap_m: float) -> float:
    """The lead car's visual angle theta = 2 atan(w / (2 d)) (sec. 4.1: its size is the distance cue)."""
    if gap_m <= 0.0:
        return math.pi
    return 2.0 * math.atan(width_m / (2.0 * gap_m))


@kernel
def gap_from_visual_angle(width_m: float, theta_rad: float) -> float:
    """Inverse of :func:`visual_angle`: d = w / (2 tan(theta / 2))."""
    if theta_rad <= 0.0:
        return math.inf
    return width_m / (2.0 * math.tan(0.5 * theta_rad))
