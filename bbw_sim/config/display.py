"""Display configuration: the pydantic model for ``display.yaml`` (packaged default, or a lab copy).

The documented defaults (and where they come from) live in the YAML file; this
module only states what is *allowed*, in the style of :mod:`bbw_sim.config`
(unknown keys, wrong types and non-physical values are one
:class:`~bbw_sim.errors.ConfigError` line naming file, key, value and rule).

The lead car's *width* is deliberately not here: the physics (vehicle config,
``lead_car.width_m``) owns it, because the visual angle the subject sees and
the gap the physics computes must use the same car.  Callers pass it to the
renderer; without one, :func:`default_lead_width_m` reads the packaged
vehicle config.  The frame rate is not here either: it is the display rate of
``timing.yaml`` (:func:`default_frame_rate_hz`), which the loop publishes at.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

from pydantic import Field, model_validator

from .files import default_path
from .loader import load
from .schema import NonNeg, Pos, TimingConfig, VehicleConfig, _Strict

if TYPE_CHECKING:
    from .simconfig import SimConfig

DEFAULT_DISPLAY_CONFIG = default_path("config", "display.yaml")


def default_lead_width_m() -> float:
    """m, the lead car's width from the packaged vehicle config (when a caller passes none)."""
    vehicle: VehicleConfig = load(VehicleConfig, default_path("config", "vehicle.yaml"))
    return vehicle.lead_car.width_m


def default_frame_rate_hz() -> float:
    """Hz, the display rate from the packaged timing config (when a caller passes none)."""
    timing: TimingConfig = load(TimingConfig, default_path("config", "timing.yaml"))
    return timing.display_rate_hz


Fraction01 = Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)]
Colour = tuple[
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
    Annotated[int, Field(ge=0, le=255)],
]
PixelCount = Annotated[int, Field(ge=64, le=16384)]


class WindowConfig(_Strict):
    width_px: PixelCount
    height_px: PixelCount
    fullscreen: bool = False
    title: str = "bbw-sim"


class CameraConfig(_Strict):
    """Pinhole camera at the subject's eye; focal length follows from the FOV."""

    horizontal_fov_deg: Annotated[float, Field(gt=1, lt=170, allow_inf_nan=False)]
    eye_height_m: Pos
    horizon_fraction: Fraction01  # horizon row / window height, from the top


class RoadConfig(_Strict):
    lane_width_m: Pos
    edge_line_width_m: Pos


class LeadCarLook(_Strict):
    """Drawing proportions of the lead car's rear view (its width comes from the caller)."""

    height_m: Pos
    min_detail_width_px: Annotated[int, Field(ge=1, le=1000)]


class SpeedometerConfig(_Strict):
    """Dial: the needle angle is linear in speed over ``sweep_deg`` (see renderer.needle_angle_rad)."""

    min_kmh: NonNeg
    max_kmh: Pos
    sweep_deg: Annotated[float, Field(gt=0, le=350, allow_inf_nan=False)]
    major_tick_kmh: Pos
    minor_tick_kmh: Pos
    radius_fraction: Fraction01  # dial radius / window height
    centre_x_fraction: Fraction01  # dial centre / window width
    centre_y_fraction: Fraction01  # dial centre / window height, from the top

    @model_validator(mode="after")
    def _range(self) -> SpeedometerConfig:
        if not self.max_kmh > self.min_kmh:
            raise ValueError(f"max_kmh ({self.max_kmh}) must be above min_kmh ({self.min_kmh})")
        if self.minor_tick_kmh > self.major_tick_kmh:
            raise ValueError(
                f"minor_tick_kmh ({self.minor_tick_kmh}) must not exceed major_tick_kmh ({self.major_tick_kmh})"
            )
        return self


class Colours(_Strict):
    sky: Colour
    ground: Colour
    road: Colour
    road_line: Colour
    dashboard: Colour
    car_body: Colour
    car_window: Colour
    car_lights: Colour
    car_bumper: Colour
    car_tyres: Colour
    car_plate: Colour
    dial_face: Colour
    dial_ring: Colour
    dial_text: Colour
    needle: Colour
    text: Colour
    panel: Colour
    estop: Colour
    collision: Colour


class Texts(_Strict):
    idle: str
    practice: str
    rating_question: str
    break_: str = Field(alias="break")
    break_left: str = "{minutes}:{seconds:02d} left"  # the countdown under the break text (Snapshot.t_s > 0)
    end: str
    collision: str
    estop: str
    estop_requested: str
    estop_hint: str

    model_config = _Strict.model_config | {"populate_by_name": True}


class DisplayConfig(_Strict):
    window: WindowConfig
    event_poll_hz: Annotated[float, Field(gt=0, le=2000, allow_inf_nan=False)]
    camera: CameraConfig
    road: RoadConfig
    lead_car: LeadCarLook
    speedometer: SpeedometerConfig
    dashboard_fraction: Fraction01  # bottom band / window height
    show_abs_lamp: bool
    show_trial_number: bool
    colours: Colours
    texts: Texts
    messages: dict[Annotated[int, Field(ge=1)], str] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _layout(self) -> DisplayConfig:
        if self.camera.horizon_fraction >= 1 - self.dashboard_fraction:
            raise ValueError(
                f"camera.horizon_fraction ({self.camera.horizon_fraction}) must lie above the "
                f"dashboard (1 - dashboard_fraction = {1 - self.dashboard_fraction:g})"
            )
        return self


def load_display_config(path: str | Path | None = None) -> DisplayConfig:
    """Read and validate the packaged ``display.yaml`` (or ``path``); errors are one ConfigError line."""
    return load(DisplayConfig, DEFAULT_DISPLAY_CONFIG if path is None else path)


def display_parts(cfg: SimConfig) -> tuple[DisplayConfig, float, float]:
    """What the subject's display takes of a run's config: display.yaml of the run's config folder (a
    lab's copy beside its vehicle.yaml, else the packaged one), the lead car's width in m (the
    physics' own, so the visual angle matches the gap) and the display rate in Hz."""
    lab_copy = cfg.files["vehicle"].parent / "display.yaml"  # the run's config folder (packaged or a lab's)
    look = load_display_config(lab_copy if lab_copy.is_file() else None)
    return look, cfg.vehicle.lead_car.width_m, cfg.timing.display_rate_hz
