"""The five test models of sec. 4.2, from config/models.yaml.

=====  =====  ==========================================================
Model  ABS    pedal
=====  =====  ==========================================================
1      no     nominal feel
2      yes    nominal feel; vibration while ABS is active (the cue)
3      yes    stiffness x0.5 while ABS is active, no vibration (design 1)
4      yes    stiffness x0.5 on a wet/icy road (perfect sensor; design 2)
5      yes    nominal feel; the vibration filtered out
=====  =====  ==========================================================
"""

from __future__ import annotations

from dataclasses import dataclass

from ..config import ModelsConfig, PedalConfig, SystemModel
from ..errors import UserError
from .pedal_feel import RenderedFeel


@dataclass(frozen=True, slots=True)
class BrakeSystem:
    number: int
    description: str
    abs_enabled: bool
    feel: RenderedFeel
    soften_on: str
    softened_scale: float

    def stiffness_scale(self, abs_active: bool, road_wet_icy: bool) -> float:
        """The factor on the static pedal stiffness in this tick (1 = nominal)."""
        if self.soften_on == "abs_active" and abs_active:
            return self.softened_scale
        if self.soften_on == "wet_icy_road" and road_wet_icy:
            return self.softened_scale
        return 1.0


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
    return BrakeSystem(number, m.description, m.abs, feel, m.soften_on, m.stiffness_scale)
