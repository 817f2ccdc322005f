"""The simulated driver: decides when and how hard to brake from what a subject sees.

A subject in the simulator (sec. 4.1) sees only the lead car's visual angle
theta (its size on the screen) and the speedometer.  The simulated driver
perceives those at the display rate and estimates, over a short window:

* the gap d = w / (2 tan(theta/2)) (it knows the car's width, as people know
  car sizes) and the closing speed -dd/dt; the looming rate
  (dtheta/dt) / theta ~ closing / d;
* the lead car's speed (own speed minus closing speed) and its deceleration,
  and its own deceleration from the speedometer.

Behaviour (sec. 2.2's two kinds of braking):

1. FOLLOW: foot over the pedal.  When the looming rate exceeds a threshold the
   driver has seen the lead car brake; after a reaction time (this driver's
   mean, plus trial-to-trial noise from the seed) it acts.
2. From then on, at every look, it judges the threat from what it sees: the
   deceleration it needs to stop ``target_stop_gap_m`` behind where the lead
   car will stop, and at least that which stops it closing in (v_c^2 / 2d =
   v_c / (2 TTC), the "deceleration rate to avoid a crash" of traffic-conflict
   studies), from the gap (the visual angle), the looming rate (TTC = theta /
   (dtheta/dt) = d / v_c) and the lead car's deceleration as it sees it.  Above
   this driver's ``emergency_decel_m_s2``: EMERGENCY, the preprogrammed reach
   of sec. 2.2 to x0 far beyond the maximum stroke (one minimum-jerk movement),
   held to the stop.  The road never enters the decision: the driver cannot see
   it (on a wet road the lead car can brake only as hard as the road lets it,
   so a wet emergency looks milder than a dry one; that is the road's doing).
   Otherwise NORMAL: x0 below 10 cm, corrected at every look with a
   minimum-jerk submovement towards the stroke its internal model says gives
   the required deceleration (to stop ``target_stop_gap_m`` behind where the
   lead car will stop; learned map, dry road and nominal pedal), plus an
   integral correction from the deceleration it feels from the speedometer.
   The driver's internal model of the pedal is the nominal feel: when the
   pedal is softer (Models 3, 4) the same command presses it deeper (sec. 2.2).
   Below ``hold_below_speed_m_s`` it keeps at least ``hold_stroke_m``: it covers
   the stop rather than letting the car creep (the car has no gas pedal and
   returns to cruise speed when the pedal is released).
3. STOPPED: the speedometer reads zero; the foot stays on the pedal.
"""

from __future__ import annotations

import enum
import math
from typing import Any, NamedTuple

from ..config import DriverConfig
from ..kernel import kernel
from .lead_car import gap_from_visual_angle
from .leg import CNSCommand, LegParams, Submovement, cns_at, cns_final, cns_toward, command_for_stroke
from .pedal_feel import Surface, SurfaceParams, surface_force
from .population import DriverTraits, TrialNoise

# Below this own speed (m/s) the driver reads the speedometer as zero.
_STOPPED_READING_M_S = 0.15
# Smallest lead deceleration (m/s^2) the driver takes as "the lead car is stopping".
_LEAD_STOPPING_DECEL_M_S2 = 0.3
# A correction smaller than this (m of CNS command) is not made.
_MIN_CORRECTION_M = 0.0005
# Room for live submovements: one is started at most at every look, and the longest lasts
# max(movement time, reach time); this many looks' worth more is kept spare.
_SPARE_SUBMOVEMENTS = 2


class Mode(enum.IntEnum):
    FOLLOW = 0
    REACT = 1
    NORMAL = 2
    EMERGENCY = 3
    STOPPED = 4


#: a table of numbers the kernels index and change: a float64 array when compiled, a list (of lists) in
#: plain Python
Table = Any

MODE_FOLLOW, MODE_REACT, MODE_NORMAL, MODE_EMERGENCY, MODE_STOPPED = (int(m) for m in Mode)
#: columns of the percept history and of the lead-speed history
PERCEPT_T, PERCEPT_GAP, PERCEPT_SPEED = range(3)
LEAD_T, LEAD_V = range(2)


class DriverParams(NamedTuple):
    """One driver in one trial, as numbers (config, traits and this trial's noise)."""

    leg: LegParams
    pedal: SurfaceParams  # the driver's internal model of the pedal: the nominal feel
    width_m: float
    max_stroke_m: float
    looming_threshold_1_s: float
    perception_period_s: float
    release_when_stopped: bool
    target_stop_gap_m: float
    min_planning_gap_m: float
    movement_time_s: float
    decel_gain_m_per_m_s2_s: float
    decel_per_stroke_m_s2_per_m: float
    hold_below_speed_m_s: float
    hold_stroke_m: float
    max_command_m: float
    emergency_decel_m_s2: float
    reaction_time_s: float
    reach_command_m: float
    reach_time_s: float


#: the driver's scalar state: one table of numbers (a float64 array when compiled, a list in plain
#: Python), these its slots (the histories and the submovements are tables beside it; NaN: not yet)
(
    S_MODE,
    S_T_DETECT,
    S_T_ACT,
    S_T_EMERGENCY,
    S_INTEGRAL,
    S_REQUIRED_DECEL,
    S_CLOSING,
    S_LEAD_DECEL,
    S_OWN_DECEL,
    S_LAST_SPEED,
    S_HIST_HEAD,
    S_HIST_LEN,
    S_LEAD_HEAD,
    S_LEAD_LEN,
    S_CNS_BASE,
    S_N_SUBS,
) = range(16)
N_STATE = 16


@kernel
def _ring_put(s: Table, head_slot: int, len_slot: int, capacity: int) -> int:
    """Where the next entry of a ring buffer goes (the oldest is dropped when full, as a deque with
    maxlen); updates its head and length in ``s``."""
    head, length = int(s[head_slot]), int(s[len_slot])
    if length < capacity:
        s[len_slot] = length + 1
        return (head + length) % capacity
    s[head_slot] = (head + 1) % capacity
    return head


@kernel
def driver_required_decel(p: DriverParams, s: Table, gap_m: float, speed_m_s: float) -> float:
    """Deceleration that stops ``target_stop_gap_m`` behind the lead car's stopping point,
    and at least that which keeps a constant-speed lead car from being closed in on."""
    closing, lead_decel = s[S_CLOSING], s[S_LEAD_DECEL]
    lead_v = max(0.0, speed_m_s - closing)
    room = gap_m - p.target_stop_gap_m
    need = 0.0
    if lead_decel > _LEAD_STOPPING_DECEL_M_S2 or lead_v < _STOPPED_READING_M_S:
        lead_stop = lead_v * lead_v / (2.0 * lead_decel) if lead_v >= _STOPPED_READING_M_S else 0.0
        need = speed_m_s * speed_m_s / (2.0 * max(room + lead_stop, p.min_planning_gap_m))
    if closing > 0.0:
        need = max(need, closing**2 / (2.0 * max(room, p.min_planning_gap_m)))
    return need


@kernel
def driver_estimate(s: Table, hist: Table, lead: Table, t: float, gap: float, speed: float) -> None:
    """Add a percept to the window; re-estimate closing speed, own and lead deceleration."""
    slot = _ring_put(s, S_HIST_HEAD, S_HIST_LEN, len(hist))
    hist[slot][PERCEPT_T] = t
    hist[slot][PERCEPT_GAP] = gap
    hist[slot][PERCEPT_SPEED] = speed
    head = int(s[S_HIST_HEAD])
    old_t, old_gap, old_speed = hist[head][PERCEPT_T], hist[head][PERCEPT_GAP], hist[head][PERCEPT_SPEED]
    dt = t - old_t
    if dt <= 0.0 or not (math.isfinite(gap) and math.isfinite(old_gap)):
        return
    closing = (old_gap - gap) / dt
    s[S_CLOSING] = closing
    s[S_OWN_DECEL] = (old_speed - speed) / dt
    # the closing speed is the window's mean: take the lead car's speed against the window's mean own
    # speed too (both belong to the window's middle), or every change of own braking would look like
    # the lead car braking harder
    lslot = _ring_put(s, S_LEAD_HEAD, S_LEAD_LEN, len(lead))
    lead[lslot][LEAD_T] = t
    lead[lslot][LEAD_V] = 0.5 * (speed + old_speed) - closing
    lhead = int(s[S_LEAD_HEAD])
    t0, v0 = lead[lhead][LEAD_T], lead[lhead][LEAD_V]
    if t > t0:
        s[S_LEAD_DECEL] = (v0 - lead[lslot][LEAD_V]) / (t - t0)


@kernel
def driver_toward(s: Table, subs: Table, t: float, target_m: float, duration_s: float) -> None:
    base, n = cns_toward(s[S_CNS_BASE], subs, int(s[S_N_SUBS]), t, target_m, duration_s)
    s[S_CNS_BASE] = base
    s[S_N_SUBS] = n


@kernel
def driver_modulate(p: DriverParams, s: Table, subs: Table, t: float) -> None:
    """Normal braking: correct the command toward the stroke that gives the needed deceleration."""
    a_des = s[S_REQUIRED_DECEL]
    integral = s[S_INTEGRAL]
    if not math.isnan(s[S_T_ACT]) and t > s[S_T_ACT]:
        integral += p.decel_gain_m_per_m_s2_s * (a_des - s[S_OWN_DECEL]) * p.perception_period_s
        lim = 0.5 * p.max_stroke_m
        integral = min(max(integral, -lim), lim)
        s[S_INTEGRAL] = integral
    stroke = a_des / p.decel_per_stroke_m_s2_per_m + integral
    if s[S_LAST_SPEED] < p.hold_below_speed_m_s:
        stroke = max(stroke, p.hold_stroke_m)  # covering the stop: never let the car creep
    stroke = min(max(stroke, 0.0), p.max_stroke_m)
    if stroke <= 0.0:
        target = 0.0  # foot resting on the pad
    else:
        target = command_for_stroke(p.leg, stroke, surface_force(p.pedal, stroke, 0.0))
    target = min(target, p.max_command_m)
    if abs(target - cns_final(s[S_CNS_BASE], subs, int(s[S_N_SUBS]))) > _MIN_CORRECTION_M:
        driver_toward(s, subs, t, target, p.movement_time_s)


@kernel
def driver_perceive(
    p: DriverParams, s: Table, hist: Table, lead: Table, subs: Table, t: float, theta_rad: float, speed_m_s: float
) -> None:
    """One look at the display (the VisualCue): update estimates, decide, correct the command."""
    gap = gap_from_visual_angle(p.width_m, theta_rad)
    driver_estimate(s, hist, lead, t, gap, speed_m_s)
    mode = int(s[S_MODE])
    if mode == MODE_FOLLOW:
        looming = s[S_CLOSING] / gap if math.isfinite(gap) and gap > 0.0 else 0.0
        if looming > p.looming_threshold_1_s:
            s[S_MODE] = MODE_REACT
            s[S_T_DETECT] = t
        return
    if mode == MODE_REACT:
        if t < s[S_T_DETECT] + p.reaction_time_s:
            return
        s[S_T_ACT] = t
        mode = MODE_NORMAL
        s[S_MODE] = mode
    s[S_LAST_SPEED] = speed_m_s
    if speed_m_s < _STOPPED_READING_M_S and (mode == MODE_NORMAL or mode == MODE_EMERGENCY):
        s[S_MODE] = MODE_STOPPED
        if p.release_when_stopped:
            driver_toward(s, subs, t, p.leg.rest_position_m, p.movement_time_s)
        return
    if mode == MODE_STOPPED:
        return
    s[S_REQUIRED_DECEL] = driver_required_decel(p, s, gap, speed_m_s)
    if mode == MODE_NORMAL and s[S_REQUIRED_DECEL] > p.emergency_decel_m_s2:
        s[S_MODE] = MODE_EMERGENCY
        s[S_T_EMERGENCY] = t
        driver_toward(s, subs, t, p.reach_command_m, p.reach_time_s)
        return
    if mode == MODE_NORMAL:
        driver_modulate(p, s, subs, t)


@kernel
def driver_command(s: Table, subs: Table, t: float) -> tuple[float, float]:
    """The CNS command (x0, dx0/dt) at time t (as Python floats, whatever the tables hold)."""
    x0, xd0 = cns_at(s[S_CNS_BASE], subs, int(s[S_N_SUBS]), t)
    return float(x0), float(xd0)


def _none_if_nan(x: float) -> float | None:
    return None if math.isnan(x) else float(x)


class SimulatedDriver:
    """Deterministic for a given seed; no clock, no I/O: times are passed in.  The state is four
    tables (the scalars ``s``, percepts, lead speeds, submovements); the kernels above step them."""

    def __init__(
        self,
        cfg: DriverConfig,
        traits: DriverTraits,
        noise: TrialNoise,
        nominal_pedal: Surface,
        lead_width_m: float,
        max_stroke_m: float,
    ) -> None:
        self.traits = traits
        self.noise = noise
        leg = traits.leg
        d, n = cfg.decision, cfg.normal
        self.reaction_time_s = noise.reaction_time_s
        self.p = DriverParams(
            leg,
            SurfaceParams.of(nominal_pedal),
            float(lead_width_m),
            float(max_stroke_m),
            float(d.looming_threshold_1_s),
            float(d.perception_period_s),
            bool(d.release_when_stopped),
            float(n.target_stop_gap_m),
            float(n.min_planning_gap_m),
            float(n.movement_time_s),
            float(n.decel_gain_m_per_m_s2_s),
            float(n.decel_per_stroke_m_s2_per_m),
            float(n.hold_below_speed_m_s),
            float(n.hold_stroke_m),
            float(n.max_command_m),
            float(traits.emergency_decel_m_s2),
            float(noise.reaction_time_s),
            float(noise.reach_command_m),
            float(noise.reach_time_s),
        )
        window = max(2, int(round(d.estimation_window_s / d.perception_period_s)) + 1)
        longest = max(n.movement_time_s, noise.reach_time_s)
        # lists of floats here (plain Python indexes a list faster than an array); the compiled trial
        # copies them into arrays and back (bbw_sim.trial.fastloop)
        self.hist = [[0.0] * 3 for _ in range(window)]
        self.lead = [[0.0] * 2 for _ in range(window)]
        self.subs = [[0.0] * 3 for _ in range(int(math.ceil(longest / d.perception_period_s)) + _SPARE_SUBMOVEMENTS)]
        self.s = [0.0] * N_STATE
        self.s[S_T_DETECT] = self.s[S_T_ACT] = self.s[S_T_EMERGENCY] = math.nan
        self.s[S_MODE] = MODE_FOLLOW
        self.s[S_LAST_SPEED] = math.inf
        self.s[S_CNS_BASE] = float(leg.rest_position_m)

    # ----------------------------------------------------------------- perception
    def perceive(self, t: float, theta_rad: float, speed_m_s: float) -> None:
        """One look at the display (the VisualCue): update estimates, decide, correct the command."""
        driver_perceive(self.p, self.s, self.hist, self.lead, self.subs, t, theta_rad, speed_m_s)

    def required_decel(self, gap_m: float, speed_m_s: float) -> float:
        return driver_required_decel(self.p, self.s, gap_m, speed_m_s)

    # ----------------------------------------------------------------- action
    def command(self, t: float) -> tuple[float, float]:
        """The CNS command (x0, dx0/dt) at time t."""
        x0, xd0 = driver_command(self.s, self.subs, t)
        return float(x0), float(xd0)

    # ----------------------------------------------------------------- what it is doing
    mode = property(lambda self: Mode(int(self.s[S_MODE])))
    t_detect_s = property(lambda self: _none_if_nan(self.s[S_T_DETECT]))
    t_act_s = property(lambda self: _none_if_nan(self.s[S_T_ACT]))
    t_emergency_s = property(lambda self: _none_if_nan(self.s[S_T_EMERGENCY]))
    required_decel_m_s2 = property(lambda self: float(self.s[S_REQUIRED_DECEL]))
    closing_m_s = property(lambda self: float(self.s[S_CLOSING]))
    lead_decel_m_s2 = property(lambda self: float(self.s[S_LEAD_DECEL]))
    own_decel_m_s2 = property(lambda self: float(self.s[S_OWN_DECEL]))

    @property
    def cns(self) -> CNSCommand:
        return CNSCommand(
            float(self.s[S_CNS_BASE]),
            tuple(Submovement(*map(float, row)) for row in self.subs[: int(self.s[S_N_SUBS])]),
        )
