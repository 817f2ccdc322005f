"""The driver's leg (sec. 2.2, Figs. 6-7): equilibrium-point control.

The CNS fires a smooth, preprogrammed kinematic command x0(t) to the
musculo-skeletal system, a mass-spring-damper with no feedback (Won & Hogan
1995; Park 1999):

    F_leg = K (x0 - x) + B (dx0/dt - dx/dt),   limited to [-max_pull, max_force]

x0 is built from minimum-jerk point-to-point profiles (symmetric bell-shaped
speed, Fig. 6b).  Emergency braking is one such reach to a command far beyond
the maximum stroke; normal braking modulates x0 below 10 cm by adding
overlapping minimum-jerk submovements (Flash & Henis 1991), so the command is
smooth however often the driver corrects it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from ..kernel import kernel


@kernel
def minimum_jerk(tau: float) -> tuple[float, float]:
    """Normalised minimum-jerk position and velocity (d/dtau) at tau in [0, 1]:
    s = 10 tau^3 - 15 tau^4 + 6 tau^5."""
    if tau <= 0.0:
        return 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0
    t2 = tau * tau
    return t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2), 30.0 * t2 * (1.0 - 2.0 * tau + t2)


class Submovement(NamedTuple):
    t_start_s: float
    amplitude_m: float
    duration_s: float


#: columns of a submovement table (one row a submovement, in the order they were started): a 2-D
#: float64 array when compiled, a list of lists in plain Python (where a list is the faster)
SUB_T_START, SUB_AMPLITUDE, SUB_DURATION = range(3)


@kernel
def cns_at(base_m: float, subs: Any, n: int, t: float) -> tuple[float, float]:
    """(x0, dx0/dt) at time t of base + the first ``n`` submovements of ``subs``."""
    x = base_m
    xd = 0.0
    for k in range(n):
        dur = subs[k][SUB_DURATION]
        amp = subs[k][SUB_AMPLITUDE]
        p, v = minimum_jerk((t - subs[k][SUB_T_START]) / dur)
        x += amp * p
        xd += amp * v / dur
    return x, xd


@kernel
def cns_final(base_m: float, subs: Any, n: int) -> float:
    """Where the command comes to rest once every submovement is done."""
    total = 0.0
    for k in range(n):
        total += subs[k][SUB_AMPLITUDE]
    return base_m + total


@kernel
def cns_toward(base_m: float, subs: Any, n: int, t: float, target_m: float, duration_s: float) -> tuple[float, int]:
    """Add a submovement starting at t that brings the final command to ``target_m``: the
    submovements done by t are folded into the base, the live ones kept in order (``subs`` is
    changed in place; it must have room for one more).  Returns (base, count)."""
    done = 0.0
    live = 0
    for k in range(n):
        if t >= subs[k][SUB_T_START] + subs[k][SUB_DURATION]:
            done += subs[k][SUB_AMPLITUDE]
        else:
            subs[live][SUB_T_START] = subs[k][SUB_T_START]
            subs[live][SUB_AMPLITUDE] = subs[k][SUB_AMPLITUDE]
            subs[live][SUB_DURATION] = subs[k][SUB_DURATION]
            live += 1
    base = base_m + done
    subs[live][SUB_T_START] = t
    subs[live][SUB_AMPLITUDE] = target_m - cns_final(base, subs, live)
    subs[live][SUB_DURATION] = duration_s
    return base, live + 1


class CNSCommand(NamedTuple):
    """x0(t) = base + sum of minimum-jerk submovements (an immutable value; the kernels above
    work on an array of submovements)."""

    base_m: float
    subs: tuple[Submovement, ...] = ()

    def _array(self, room: int = 0) -> list[list[float]]:
        return [list(s) for s in self.subs] + [[0.0, 0.0, 0.0] for _ in range(room)]

    @property
    def final_m(self) -> float:
        """Where the command comes to rest once every submovement is done."""
        return cns_final(self.base_m, self._array(), len(self.subs))

    def at(self, t: float) -> tuple[float, float]:
        """(x0, dx0/dt) at time t."""
        return cns_at(self.base_m, self._array(), len(self.subs), t)

    def toward(self, t: float, target_m: float, duration_s: float) -> CNSCommand:
        """Add a submovement starting at t that brings the final command to ``target_m``."""
        a = self._array(room=1)
        base, n = cns_toward(self.base_m, a, len(self.subs), t, target_m, duration_s)
        return CNSCommand(base, tuple(Submovement(*map(float, row)) for row in a[:n]))


class LegParams(NamedTuple):
    """One driver's leg (drawn by :func:`bbw_sim.models.population.draw_driver`) and its contact.

    The contact of the shoe sole and the plantar soft tissue with the pad is a
    Hunt & Crossley (1975) contact: F_c = k_c d (1 + c_c dd/dt) for penetration
    d > 0, never negative (the foot pushes, it cannot pull).  Its damping grows
    with the penetration, so there is no force step at first touch and no
    sticking at release, and an impact at speed v keeps a restitution of about
    1 - (2/3) c_c v: a soft foot does not bounce off the pad.
    """

    mass_kg: float
    stiffness_n_per_m: float
    damping_n_s_per_m: float
    max_force_n: float
    max_pull_n: float
    rest_position_m: float
    contact_stiffness_n_per_m: float
    contact_damping_s_per_m: float

    def force(self, x0: float, xd0: float, x: float, xd: float) -> float:
        """Equilibrium-point leg force on the foot (positive pushes the pedal)."""
        return leg_force(self, x0, xd0, x, xd)

    def contact_force(self, penetration_m: float, rate_m_s: float) -> float:
        """Hunt-Crossley contact force of the foot on the pad (0 without contact)."""
        return contact_force(self, penetration_m, rate_m_s)

    def command_for_stroke(self, stroke_m: float, pedal_force_n: float) -> float:
        """The CNS command that holds the pedal at ``stroke_m`` against ``pedal_force_n`` at rest
        (:func:`command_for_stroke`)."""
        return command_for_stroke(self, stroke_m, pedal_force_n)


@kernel
def leg_force(leg: LegParams, x0: float, xd0: float, x: float, xd: float) -> float:
    """Equilibrium-point leg force on the foot (positive pushes the pedal)."""
    f = leg.stiffness_n_per_m * (x0 - x) + leg.damping_n_s_per_m * (xd0 - xd)
    if f > leg.max_force_n:
        return leg.max_force_n
    if f < -leg.max_pull_n:
        return -leg.max_pull_n
    return f


@kernel
def contact_force(leg: LegParams, penetration_m: float, rate_m_s: float) -> float:
    """Hunt-Crossley contact force of the foot on the pad (0 without contact)."""
    if penetration_m <= 0.0:
        return 0.0
    f = leg.contact_stiffness_n_per_m * penetration_m * (1.0 + leg.contact_damping_s_per_m * rate_m_s)
    return f if f > 0.0 else 0.0


@kernel
def command_for_stroke(leg: LegParams, stroke_m: float, pedal_force_n: float) -> float:
    """The CNS command that holds the pedal at ``stroke_m`` against ``pedal_force_n`` at rest:
    leg spring and contact in series, K (x0 - x_f) = F and x_f = x + F / k_c, so
    x0 = x + F (1/K + 1/k_c) (the driver's internal model of its own leg)."""
    return stroke_m + pedal_force_n * (1.0 / leg.stiffness_n_per_m + 1.0 / leg.contact_stiffness_n_per_m)
