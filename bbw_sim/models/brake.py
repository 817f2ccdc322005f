"""Brake chain of the simulator (sec. 4.1.2) and the threshold ABS.

    eq. 14   F/X  = K1 / (tau1 s + 1)     booster output force from pedal stroke
             P*   = F / A_mc              master cylinder (eq. 4, spring and friction neglected)
    eq. 15   P/P* = K2 / (tau2 s + 1)     wheel-cylinder pressure
    eq. 16   T    = K P                   brake torque

First-order lags are discretised exactly for an input held over the tick
(zero-order hold), so a step reaches 1 - 1/e of its final value at t = tau.

ABS (sec. 4.1.2: "when the wheel slip exceeded a threshold, brake pressure was
relieved"): above ``slip_release`` the dump valve opens and the pressure decays
with ``dump_time_constant_s``; once the slip has recovered below
``slip_reapply`` the pressure is reapplied towards K2 P* with
``reapply_time_constant_s``.  Between the two thresholds the valve keeps its
state (hysteresis).  ABS is *active* from its first relief until the driver
releases the pedal (P* below ``release_pressure_pa``) or the car is slower than
``min_speed_m_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from ..config import BrakeConfig


@dataclass(frozen=True, slots=True)
class FirstOrderLag:
    """y' = (K u - y) / tau, exact for u held over dt."""

    gain: float
    alpha: float  # 1 - exp(-dt / tau)

    @classmethod
    def make(cls, gain: float, tau_s: float, dt: float) -> "FirstOrderLag":
        return cls(gain, 1.0 - math.exp(-dt / tau_s))

    def step(self, y: float, u: float) -> float:
        return y + (self.gain * u - y) * self.alpha


class BrakeState(NamedTuple):
    booster_force_n: float = 0.0
    master_pressure_pa: float = 0.0  # P*
    wheel_pressure_pa: float = 0.0  # P
    brake_torque_nm: float = 0.0  # T
    abs_dumping: bool = False
    abs_active: bool = False
    abs_cycles: int = 0


@dataclass(frozen=True, slots=True)
class BrakeChain:
    booster: FirstOrderLag
    hydraulics: FirstOrderLag
    reapply: FirstOrderLag
    dump_alpha: float
    area_m2: float
    brake_gain: float
    abs_enabled: bool
    slip_release: float
    slip_reapply: float
    abs_min_speed_m_s: float
    release_pressure_pa: float

    @classmethod
    def from_config(cls, c: BrakeConfig, dt: float, abs_enabled: bool) -> "BrakeChain":
        a = c.abs
        return cls(
            booster=FirstOrderLag.make(c.booster.gain_n_per_m, c.booster.time_constant_s, dt),
            hydraulics=FirstOrderLag.make(c.hydraulics.gain, c.hydraulics.time_constant_s, dt),
            reapply=FirstOrderLag.make(c.hydraulics.gain, a.reapply_time_constant_s, dt),
            dump_alpha=1.0 - math.exp(-dt / a.dump_time_constant_s),
            area_m2=c.master_cylinder_area_m2,
            brake_gain=c.brake_gain_nm_per_pa,
            abs_enabled=abs_enabled,
            slip_release=a.slip_release,
            slip_reapply=a.slip_reapply,
            abs_min_speed_m_s=a.min_speed_m_s,
            release_pressure_pa=a.release_pressure_pa,
        )

    def step(self, s: BrakeState, stroke_m: float, slip: float, speed_m_s: float) -> BrakeState:
        """One tick: stroke -> booster (eq. 14) -> P* -> ABS valve -> P (eq. 15) -> T (eq. 16)."""
        fb = self.booster.step(s.booster_force_n, stroke_m if stroke_m > 0.0 else 0.0)
        pstar = fb / self.area_m2
        dumping, active, cycles = s.abs_dumping, s.abs_active, s.abs_cycles
        if not self.abs_enabled or speed_m_s < self.abs_min_speed_m_s or pstar < self.release_pressure_pa:
            dumping = False
            active = False
        elif slip > self.slip_release:
            if not dumping:
                cycles += 1
            dumping = True
            active = True
        elif dumping and slip < self.slip_reapply:
            dumping = False
        p = s.wheel_pressure_pa
        if dumping:
            p -= p * self.dump_alpha
        elif active:
            p = self.reapply.step(p, pstar)
        else:
            p = self.hydraulics.step(p, pstar)
        return BrakeState(fb, pstar, p, self.brake_gain * p, dumping, active, cycles)
