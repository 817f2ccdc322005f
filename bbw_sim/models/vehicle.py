"""Single-wheel vehicle: the paper's two-degree-of-freedom model (sec. 4.1.1).

    eq. 11   M dv/dt = -F            (body; F is the braking friction force)
             I dw/dt = r F - T       (wheel; T the brake torque, eq. 16)
    eq. 12   F = mu(lambda) M g
    eq. 13   lambda = (v - r w) / v

Two numerical details make this well-behaved down to standstill:

* eq. 13's denominator is ``max(v, r w, slip_min_speed)``: no division by zero
  at rest, and the same expression gives the (negative) driving slip when the
  cruise accelerates the car (sec. 4.1: no gas pedal, the car returns to the
  reference speed when the brake is released).
* the slip mode is stiff at low speed (rate ~ M g mu'(lambda) (1/M + r^2/I) / v),
  so wheel and body are integrated together with sub-steps and a linearly
  implicit Euler step on (v, w); the brake acts as Coulomb friction and can
  hold the wheel locked (w = 0) but never turn it backwards; the body cannot
  roll backwards either.
"""

from __future__ import annotations

from typing import NamedTuple

from ..config import VehicleConfig
from ..kernel import kernel
from .tyre import Burckhardt, tyre_mu_slope


class WheelState(NamedTuple):
    v_m_s: float = 0.0  # body (and wheel hub) speed
    omega_rad_s: float = 0.0  # wheel rotational speed
    x_m: float = 0.0  # distance travelled
    slip: float = 0.0  # eq. 13
    friction_n: float = 0.0  # eq. 12 (positive when braking)

    @classmethod
    def rolling(cls, v_m_s: float, radius_m: float) -> WheelState:
        return cls(v_m_s, v_m_s / radius_m, 0.0, 0.0, 0.0)


class WheelParams(NamedTuple):
    mass_kg: float
    inertia_kg_m2: float
    radius_m: float
    gravity_m_s2: float
    slip_min_speed_m_s: float
    substeps: int

    @classmethod
    def from_config(cls, c: VehicleConfig) -> WheelParams:
        return cls(
            c.wheel.mass_kg,
            c.wheel.inertia_kg_m2,
            c.wheel.radius_m,
            c.gravity_m_s2,
            c.slip_min_speed_m_s,
            c.wheel_substeps,
        )


@kernel
def slip_ratio(v: float, omega: float, radius_m: float, min_speed_m_s: float) -> float:
    """Eq. 13, regularised: (v - r w) / max(v, r w, v_min), in [-1, 1]."""
    rw = radius_m * omega
    den = v if v > rw else rw
    if den < min_speed_m_s:
        den = min_speed_m_s
    return (v - rw) / den


@kernel
def step_wheel(
    p: WheelParams, tyre: Burckhardt, s: WheelState, brake_torque_nm: float, drive_torque_nm: float, dt: float
) -> WheelState:
    """Advance eqs. 11-13 by ``dt`` (in ``p.substeps`` sub-steps).

    ``brake_torque_nm`` >= 0 opposes rotation (Coulomb: it can hold w = 0);
    ``drive_torque_nm`` >= 0 is the cruise's traction torque.
    """
    h = dt / p.substeps
    m, inertia, r, g, vmin = p.mass_kg, p.inertia_kg_m2, p.radius_m, p.gravity_m_s2, p.slip_min_speed_m_s
    mg = m * g
    v, w, x = s.v_m_s, s.omega_rad_s, s.x_m
    lam = 0.0
    f = 0.0
    for _ in range(p.substeps):
        rw = r * w
        den = v if v > rw else rw
        if den < vmin:
            den = vmin
        lam = (v - rw) / den
        mu, dmu = tyre_mu_slope(tyre, lam)
        f = mu * mg
        fv = -f / m  # eq. 11, body
        fw = (r * f + drive_torque_nm - brake_torque_nm) / inertia  # eq. 11, wheel
        # linearly implicit Euler on (v, w): (1 - h J) dy = h f(y), with the slip mode's
        # Jacobian J from a = dF/dv = M g mu'(lam) / den (and dF/dw = -r a); only the
        # stabilising part (mu' > 0) is taken implicitly.
        a = mg * dmu / den
        if a < 0.0:
            a = 0.0
        ham = h * a / m
        hai = h * a / inertia
        det = 1.0 + ham + r * r * hai
        dv = h * ((1.0 + r * r * hai) * fv + r * ham * fw) / det
        dw = h * (r * hai * fv + (1.0 + ham) * fw) / det
        w_new = w + dw
        if w_new <= 0.0:
            # the brake holds the wheel (Coulomb): w = 0, the body alone against a locked tyre
            w_new = 0.0
            dv = h * fv / (1.0 + ham)
        v_new = v + dv
        if v_new > 0.0:
            v = v_new
        else:
            v = 0.0
            if brake_torque_nm >= drive_torque_nm:
                w_new = 0.0  # at rest with the brake holding: body and wheel both stand still
        w = w_new
        x += h * v
    return WheelState(v, w, x, lam, f)


class Cruise(NamedTuple):
    """The car returns gently to the reference speed when the pedal is released (sec. 4.1)."""

    reference_speed_m_s: float
    max_accel_m_s2: float
    speed_gain_1_s: float
    release_stroke_m: float
    mass_kg: float
    inertia_kg_m2: float
    radius_m: float

    @classmethod
    def from_config(cls, c: VehicleConfig) -> Cruise:
        k = c.cruise
        return cls(
            k.reference_speed_m_s,
            k.max_accel_m_s2,
            k.speed_gain_1_s,
            k.release_stroke_m,
            c.wheel.mass_kg,
            c.wheel.inertia_kg_m2,
            c.wheel.radius_m,
        )

    def drive_torque(self, v_m_s: float, stroke_m: float) -> float:
        """Traction torque (N*m) that accelerates body and wheel at the commanded rate."""
        return drive_torque(self, v_m_s, stroke_m)


@kernel
def drive_torque(c: Cruise, v_m_s: float, stroke_m: float) -> float:
    """Traction torque (N*m) that accelerates body and wheel at the commanded rate."""
    if stroke_m >= c.release_stroke_m:
        return 0.0
    a = c.speed_gain_1_s * (c.reference_speed_m_s - v_m_s)
    if a <= 0.0:
        return 0.0
    if a > c.max_accel_m_s2:
        a = c.max_accel_m_s2
    return a * (c.mass_kg * c.radius_m + c.inertia_kg_m2 / c.radius_m)
