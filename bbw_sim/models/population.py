"""Drivers that differ: each simulated driver's own leg, reach and timing, and its trial-to-trial noise.

A driver is fixed by its index (a session's subject, or ``--driver N``).
Driver 0 is the mean driver, every trait at its population mean; the traits of
drivers 1, 2, ... are drawn once from the distributions of config/driver.yaml
(each a normal, clipped to its physiological range) by a generator seeded with
the index alone, so the same driver brings the same leg to every trial, model and
seed.  What changes from trial to trial (reaction time, the reach's amplitude
and duration: motor noise) is drawn from the trial's own seed
(:func:`bbw_sim.trial.spec.trial_rngs`).  So ``(driver, seed)`` fixes a trial.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..config import DriverConfig
from ..config.schema import Spread
from .leg import LegParams

#: Mixed into the seed of a driver's traits so that driver k and trial seed k draw unrelated numbers.
POPULATION_SEED_KEY = 0x0B0D1E5
#: The driver whose every trait is the population mean.
MEAN_DRIVER = 0
#: The largest driver index (the draws are seeded with it).
MAX_DRIVER_INDEX = 2**31 - 1


@dataclass(frozen=True, slots=True)
class DriverTraits:
    """What makes one simulated driver that driver (drawn by :func:`draw_driver`)."""

    index: int
    body_mass_kg: float
    leg: LegParams
    damping_ratio: float
    reach_command_m: float  # emergency: the final CNS command x0, far beyond the maximum stroke
    reach_time_s: float  # emergency: the minimum-jerk duration of the reach
    reaction_time_s: float  # this driver's mean, from seeing the lead car brake to moving the foot
    emergency_decel_m_s2: float  # above this needed deceleration (as seen) the driver brakes in an emergency

    def as_dict(self) -> dict[str, float]:
        g = self.leg
        return {
            "driver": self.index,
            "body_mass_kg": self.body_mass_kg,
            "leg_mass_kg": g.mass_kg,
            "leg_stiffness_n_per_m": g.stiffness_n_per_m,
            "leg_damping_n_s_per_m": g.damping_n_s_per_m,
            "leg_damping_ratio": self.damping_ratio,
            "leg_max_force_n": g.max_force_n,
            "reach_command_m": self.reach_command_m,
            "reach_time_s": self.reach_time_s,
            "reaction_time_s": self.reaction_time_s,
            "emergency_decel_m_s2": self.emergency_decel_m_s2,
        }


def _draw(rng: np.random.Generator, s: Spread) -> float:
    v = float(rng.normal(s.mean, s.sd)) if s.sd > 0 else s.mean
    return min(max(v, s.min), s.max)


def draw_driver(cfg: DriverConfig, index: int) -> DriverTraits:
    """Driver ``index``'s traits: the same for every trial of that driver.  Driver 0 is the
    mean driver (:func:`mean_driver`: the default of ``bbw-sim trial``, a representative demo);
    drivers 1, 2, ... are drawn from the population."""
    if not (0 <= index <= MAX_DRIVER_INDEX):
        raise ValueError(f"driver index {index} outside 0..{MAX_DRIVER_INDEX}")
    if index == MEAN_DRIVER:
        return mean_driver(cfg)
    rng = np.random.default_rng(np.random.SeedSequence([POPULATION_SEED_KEY, index]))
    return _traits(cfg, index, lambda s: _draw(rng, s))


def mean_driver(cfg: DriverConfig) -> DriverTraits:
    """The driver with every trait at its population mean (driver 0)."""
    return _traits(cfg, MEAN_DRIVER, lambda s: s.mean)


def _traits(cfg: DriverConfig, index: int, value: Callable[[Spread], float]) -> DriverTraits:
    lg = cfg.leg
    # one draw each, in a fixed order: adding a trait at the end leaves the others as they were
    body = value(lg.body_mass_kg)
    k = value(lg.stiffness_n_per_m)
    zeta = value(lg.damping_ratio)
    f_max = value(lg.max_force_n)
    reach = value(cfg.emergency.command_m)
    reach_t = value(cfg.emergency.movement_time_s)
    rt = value(cfg.decision.reaction_time_s)
    a_emergency = value(cfg.decision.emergency_decel_m_s2)
    m = body * lg.effective_mass_fraction
    leg = LegParams(
        mass_kg=m,
        stiffness_n_per_m=k,
        damping_n_s_per_m=2.0 * zeta * (k * m) ** 0.5,  # B = 2 zeta sqrt(K m)
        max_force_n=f_max,
        max_pull_n=lg.max_pull_n,
        rest_position_m=lg.rest_position_m,
        contact_stiffness_n_per_m=cfg.contact.stiffness_n_per_m,
        contact_damping_s_per_m=cfg.contact.damping_s_per_m,
    )
    return DriverTraits(index, body, leg, zeta, reach, reach_t, rt, a_emergency)


@dataclass(frozen=True, slots=True)
class TrialNoise:
    """This trial's deviations from the driver's own means (drawn from the trial's seed)."""

    reaction_time_s: float
    reach_command_m: float
    reach_time_s: float


def draw_trial(cfg: DriverConfig, traits: DriverTraits, rng: np.random.Generator) -> TrialNoise:
    d = cfg.decision
    cv = cfg.emergency.trial_cv
    rt = traits.reaction_time_s + (
        float(rng.normal(0.0, d.reaction_time_trial_sd_s)) if d.reaction_time_trial_sd_s > 0 else 0.0
    )
    rt = min(max(rt, d.reaction_time_s.min), d.reaction_time_s.max)
    a, b = rng.normal(0.0, cv, size=2) if cv > 0 else (0.0, 0.0)
    e = cfg.emergency
    reach = min(max(traits.reach_command_m * (1.0 + float(a)), e.command_m.min), e.command_m.max)
    reach_t = min(max(traits.reach_time_s * (1.0 + float(b)), e.movement_time_s.min), e.movement_time_s.max)
    return TrialNoise(rt, reach, reach_t)
