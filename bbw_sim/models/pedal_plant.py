"""The pedal-motor plant with the driver's foot on it (Fig. 7).

Two bodies on the stroke axis (x positive = pedal pressed):

* the pedal: pad and arm mass plus the motor's rotor inertia reflected to the
  pad (J / L^2, L the lever arm); the motor torque pushes it back towards rest
  (force = torque / L); Coulomb friction (smoothed: F_c u / sqrt(1 + u^2), u = v / v_s), viscous friction;
  stiff rubber end stops at 0 and at the maximum stroke;
* the foot: the leg mass driven by the equilibrium-point leg force
  (:mod:`bbw_sim.models.leg`), touching the pad through a compliant,
  one-sided Hunt-Crossley contact of sole and soft tissue (it can push, never pull;
  :meth:`~bbw_sim.models.leg.LegParams.contact_force`).

This is the virtual rig of CI (``bbw-sim plant``) and of simulated-time trials.
Integrated with semi-implicit Euler in sub-steps (the end stops are stiff).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ..config import PlantConfig
from ..kernel import kernel
from .leg import LegParams, contact_force, leg_force


class PlantState(NamedTuple):
    pedal_m: float = 0.0
    pedal_m_s: float = 0.0
    foot_m: float = 0.0
    foot_m_s: float = 0.0
    contact_force_n: float = 0.0  # foot on pad
    leg_force_n: float = 0.0  # CNS-driven leg force on the foot

    @classmethod
    def at_rest(cls, leg: LegParams) -> PlantState:
        return cls(0.0, 0.0, leg.rest_position_m, 0.0, 0.0, 0.0)


class PedalPlant(NamedTuple):
    mass_kg: float  # pedal plus reflected rotor inertia
    lever_arm_m: float
    coulomb_n: float
    smoothing_m_s: float
    viscous_n_s_per_m: float
    stop_k: float
    stop_b: float
    max_stroke_m: float
    substeps: int
    leg: LegParams

    @classmethod
    def from_config(cls, c: PlantConfig, leg: LegParams, lever_arm_m: float, max_stroke_m: float) -> PedalPlant:
        return cls(
            mass_kg=c.pedal_mass_kg + c.motor_inertia_kg_m2 / (lever_arm_m * lever_arm_m),
            lever_arm_m=lever_arm_m,
            coulomb_n=c.coulomb_friction_n,
            smoothing_m_s=c.friction_smoothing_m_s,
            viscous_n_s_per_m=c.viscous_friction_n_s_per_m,
            stop_k=c.end_stop_stiffness_n_per_m,
            stop_b=c.end_stop_damping_n_s_per_m,
            max_stroke_m=max_stroke_m,
            substeps=c.substeps,
            leg=leg,
        )

    def step(self, s: PlantState, motor_torque_nm: float, x0: float, xd0: float, dt: float) -> PlantState:
        """Advance by dt with the motor torque and CNS command held over the tick."""
        return plant_step(self, s, motor_torque_nm, x0, xd0, dt)


@kernel
def plant_step(c: PedalPlant, s: PlantState, motor_torque_nm: float, x0: float, xd0: float, dt: float) -> PlantState:
    """Advance by dt with the motor torque and CNS command held over the tick."""
    h = dt / c.substeps
    leg = c.leg
    xp, vp, xf, vf = s.pedal_m, s.pedal_m_s, s.foot_m, s.foot_m_s
    f_motor = -motor_torque_nm / c.lever_arm_m
    fc = 0.0
    fl = 0.0
    for _ in range(c.substeps):
        fl = leg_force(leg, x0, xd0, xf, vf)
        fc = contact_force(leg, xf - xp, vf - vp)
        # Coulomb friction F_c sign(v), regularised as F_c u / sqrt(1 + u^2) with u = v / v_s: like
        # F_c tanh(u) (which it replaced in 0.6), slope F_c / v_s at rest and +-F_c far from it (within
        # 0.15 N of tanh's at F_c = 2 N); but no libm call: tanh, five times a tick, was a large share of
        # a compiled trial's time
        u = vp / c.smoothing_m_s
        f = fc + f_motor - c.coulomb_n * u / math.sqrt(1.0 + u * u) - c.viscous_n_s_per_m * vp
        if xp < 0.0:
            f -= c.stop_k * xp + c.stop_b * vp
        elif xp > c.max_stroke_m:
            f -= c.stop_k * (xp - c.max_stroke_m) + c.stop_b * vp
        vp += h * f / c.mass_kg
        xp += h * vp
        vf += h * (fl - fc) / leg.mass_kg
        xf += h * vf
    return PlantState(xp, vp, xf, vf, fc, fl)
