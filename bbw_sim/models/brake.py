"""Brake chain of the simulator (sec. 4.1.2) and the threshold ABS.

    eq. 14   F/X  = K1 / (tau1 s + 1)     booster output force from pedal stroke
             P*   = F / A_mc              master cylinder (eq. 4, spring and friction neglected)
    eq. 15   P/P* = K2 / (tau2 s + 1)     wheel-cylinder pressure
    eq. 16   T    = K P                   brake torque

First-order lags are discretised exactly for an input held over the tick
(zero-order hold), so a step reaches 1 - 1/e of its final value at t = tau.

ABS (sec. 4.1.2: "when the wheel slip exceeded a threshold, brake pressure was
relieved"; sec. 3.2: "a further pedal depression after ABS activation makes no
difference in the braking force"), modulated as production ABS does it (Bosch
Automotive Handbook, "Antilock braking system": release, then a two-stage
build-up from the pressure that locked the wheel):

  dump     slip above ``slip_release``: the lock pressure P_lock is remembered (the
           wheel pressure at this moment) and the pressure decays through the
           dump valve with ``dump_time_constant_s``, until the slip has recovered
           below ``slip_reapply``;
  rebuild  the inlet valve opens: the pressure rises fast, ``rebuild_rate_1_s`` x
           P_lock per second, up to ``rebuild_fraction`` x P_lock;
  ramp     then it rises slowly, ``ramp_rate_1_s`` x P_lock per second, until the
           wheel slips again (the next dump, with the new P_lock).

The wheel pressure never exceeds what the master cylinder delivers (eq. 15
toward K2 P*), so a light pedal still limits it; above that, the stroke makes no
difference.  ABS is *active* from its first relief until the driver releases
the pedal (P* below ``release_pressure_pa``) or the car is slower than
``min_speed_m_s``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..config import BrakeConfig
from ..kernel import kernel


class FirstOrderLag(NamedTuple):
    """y' = (K u - y) / tau, exact for u held over dt."""

    gain: float
    alpha: float  # 1 - exp(-dt / tau)

    @classmethod
    def make(cls, gain: float, tau_s: float, dt: float) -> FirstOrderLag:
        return cls(gain, 1.0 - math.exp(-dt / tau_s))

    def step(self, y: float, u: float) -> float:
        return lag_step(self, y, u)


@kernel
def lag_step(lag: FirstOrderLag, y: float, u: float) -> float:
    return y + (lag.gain * u - y) * lag.alpha


class BrakeState(NamedTuple):
    booster_force_n: float = 0.0
    master_pressure_pa: float = 0.0  # P*
    wheel_pressure_pa: float = 0.0  # P
    brake_torque_nm: float = 0.0  # T
    abs_dumping: bool = False
    abs_active: bool = False
    abs_cycles: int = 0
    abs_phase: int = 0  # ABS_OFF, ABS_DUMP, ABS_REBUILD, ABS_RAMP
    lock_pressure_pa: float = 0.0  # P_lock: the wheel pressure at the last release onset


ABS_OFF, ABS_DUMP, ABS_REBUILD, ABS_RAMP = range(4)


class BrakeChain(NamedTuple):
    booster: FirstOrderLag
    hydraulics: FirstOrderLag
    dump_alpha: float
    rebuild_fraction: float
    rebuild_step: float  # fraction of P_lock added per tick in the fast rebuild
    ramp_step: float  # fraction of P_lock added per tick in the slow ramp
    area_m2: float
    brake_gain: float
    abs_enabled: bool
    slip_release: float
    slip_reapply: float
    abs_min_speed_m_s: float
    release_pressure_pa: float

    @classmethod
    def from_config(cls, c: BrakeConfig, dt: float, abs_enabled: bool) -> BrakeChain:
        a = c.abs
        return cls(
            booster=FirstOrderLag.make(c.booster.gain_n_per_m, c.booster.time_constant_s, dt),
            hydraulics=FirstOrderLag.make(c.hydraulics.gain, c.hydraulics.time_constant_s, dt),
            dump_alpha=1.0 - math.exp(-dt / a.dump_time_constant_s),
            rebuild_fraction=a.rebuild_fraction,
            rebuild_step=a.rebuild_rate_1_s * dt,
            ramp_step=a.ramp_rate_1_s * dt,
            area_m2=c.master_cylinder_area_m2,
            brake_gain=c.brake_gain_nm_per_pa,
            abs_enabled=abs_enabled,
            slip_release=a.slip_release,
            slip_reapply=a.slip_reapply,
            abs_min_speed_m_s=a.min_speed_m_s,
            release_pressure_pa=a.release_pressure_pa,
        )

    def step(self, s: BrakeState, stroke_m: float, slip: float, speed_m_s: float) -> BrakeState:
        return brake_step(self, s, stroke_m, slip, speed_m_s)


@kernel
def brake_step(c: BrakeChain, s: BrakeState, stroke_m: float, slip: float, speed_m_s: float) -> BrakeState:
    """One tick: stroke -> booster (eq. 14) -> P* -> ABS valve -> P (eq. 15) -> T (eq. 16)."""
    fb = lag_step(c.booster, s.booster_force_n, stroke_m if stroke_m > 0.0 else 0.0)
    pstar = fb / c.area_m2
    phase, cycles, p_lock = s.abs_phase, s.abs_cycles, s.lock_pressure_pa
    p = s.wheel_pressure_pa
    supplied = lag_step(c.hydraulics, p, pstar)  # what the master cylinder delivers (eq. 15)
    if not c.abs_enabled or speed_m_s < c.abs_min_speed_m_s or pstar < c.release_pressure_pa:
        phase = ABS_OFF
    elif slip > c.slip_release and phase != ABS_DUMP:
        phase = ABS_DUMP
        p_lock = p
        cycles += 1
    elif phase == ABS_DUMP and slip < c.slip_reapply:
        phase = ABS_REBUILD
    if phase == ABS_OFF:
        p = supplied
    elif phase == ABS_DUMP:
        p -= p * c.dump_alpha
    else:
        # the inlet valve meters the rise from P_lock, never from the pedal; only what the master
        # cylinder supplies caps it (a light pedal)
        target = c.rebuild_fraction * p_lock
        if phase == ABS_REBUILD and p < target:
            rise = p + c.rebuild_step * p_lock
            if rise >= target:
                rise = target
                phase = ABS_RAMP
        else:  # ABS_RAMP (or a dump that ended above the rebuild target: ramp on from there, never down)
            phase = ABS_RAMP
            rise = p + c.ramp_step * p_lock
        p = rise if rise < supplied else supplied
    return BrakeState(fb, pstar, p, c.brake_gain * p, phase == ABS_DUMP, phase != ABS_OFF, cycles, phase, p_lock)
