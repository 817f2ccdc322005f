"""The five test models of sec. 4.2, from config/models.yaml.

=====  =====  ==========================================================
Model  ABS    pedal
=====  =====  ==========================================================
1      no     nominal feel
2      yes    nominal feel; the ABS pulsation while ABS is active (the cue)
3      yes    stiffness x0.5 from ABS activation until the pedal is released, no vibration (design 1)
4      yes    stiffness x0.5 on a wet/icy road (perfect sensor; design 2)
5      yes    nominal feel; the pulsation filtered out (low-passed below the force JND)
=====  =====  ==========================================================

The pulsation follows the ABS pressure cycle: pushed back while the wheel pressure falls (dump),
sinking while it rises (rebuild), G (-dP/dt) / P_lock (:mod:`bbw_sim.models.pedal_feel`,
config/pedal.yaml ``vibration`` and ``vibration_filter``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from ..config import ModelsConfig, PedalConfig, SystemModel
from ..errors import UserError
from ..kernel import kernel
from .pedal_feel import RenderedFeel

#: SoftenParams.soften_on: BrakeSystem.soften_on as a number
SOFTEN_NEVER, SOFTEN_ABS_ACTIVE, SOFTEN_WET_ICY_ROAD = range(3)
SOFTEN_MODES = {"never": SOFTEN_NEVER, "abs_active": SOFTEN_ABS_ACTIVE, "wet_icy_road": SOFTEN_WET_ICY_ROAD}


class SoftenParams(NamedTuple):
    """When the pedal is softened (:meth:`BrakeSystem.softened`) as numbers, for the kernels."""

    soften_on: int
    softened_scale: float
    until_release: bool  # soft_until_release_m is set
    soft_until_release_m: float  # NaN when not set


@dataclass(frozen=True, slots=True)
class BrakeSystem:
    number: int
    description: str
    abs_enabled: bool
    feel: RenderedFeel
    soften_on: str
    softened_scale: float
    soft_until_release_m: float | None = None  # m: once softened by ABS, soft until the stroke is below this

    soften: SoftenParams = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        until = self.soft_until_release_m
        object.__setattr__(
            self,
            "soften",
            SoftenParams(
                SOFTEN_MODES[self.soften_on],
                float(self.softened_scale),
                until is not None,
                math.nan if until is None else float(until),
            ),
        )

    def softened(self, was_soft: bool, abs_active: bool, road_wet_icy: bool, stroke_m: float) -> bool:
        """Is the pedal softened in this tick?  (:func:`softened`)"""
        return softened(self.soften, was_soft, abs_active, road_wet_icy, stroke_m)

    def stiffness_scale(
        self, abs_active: bool, road_wet_icy: bool, was_soft: bool = False, stroke_m: float = 0.0
    ) -> float:
        """The factor on the static pedal stiffness in this tick (1 = nominal)."""
        return stiffness_scale(self.soften, abs_active, road_wet_icy, was_soft, stroke_m)


@kernel
def softened(p: SoftenParams, was_soft: bool, abs_active: bool, road_wet_icy: bool, stroke_m: float) -> bool:
    """Is the pedal softened in this tick?  With ``soft_until_release_m`` (Model 3) a pedal that
    ABS has softened stays soft until the driver releases it, not only while ABS works: ABS
    switches off below ``min_speed_m_s`` at the end of every stop, and a pedal that doubled its
    stiffness under the foot then (127 -> 253 N at 3.6 km/h) is a cue the paper's design never
    meant (our reading of sec. 3.2, "softened 50% upon activation of the ABS")."""
    if p.soften_on == SOFTEN_ABS_ACTIVE:
        if abs_active:
            return True
        return was_soft and p.until_release and stroke_m >= p.soft_until_release_m
    if p.soften_on == SOFTEN_WET_ICY_ROAD:
        return road_wet_icy
    return False


@kernel
def stiffness_scale(p: SoftenParams, abs_active: bool, road_wet_icy: bool, was_soft: bool, stroke_m: float) -> float:
    """The factor on the static pedal stiffness in this tick (1 = nominal)."""
    return p.softened_scale if softened(p, was_soft, abs_active, road_wet_icy, stroke_m) else 1.0


def brake_system(models: ModelsConfig, pedal: PedalConfig, number: int, control_rate_hz: float) -> BrakeSystem:
    if number not in models.models:
        raise UserError(f"unknown model {number}; the models are {', '.join(map(str, sorted(models.models)))}")
    m: SystemModel = models.models[number]
    if m.feel not in pedal.feels:
        raise UserError(
            f"model {number} names pedal feel '{m.feel}', which config/pedal.yaml does not define "
            f"(it has: {', '.join(sorted(pedal.feels))})"
        )
    feel = RenderedFeel.from_config(pedal, m.feel, m.vibration, control_rate_hz)
    return BrakeSystem(number, m.description, m.abs, feel, m.soften_on, m.stiffness_scale, m.soft_until_release_m)
