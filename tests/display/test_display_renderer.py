"""The renderer: the lead car's drawn size is the distance cue; the needle shows the speed.

Measured on rendered pixels, not only on the formulas.
"""

from __future__ import annotations

import math
import os

os.environ["SDL_VIDEODRIVER"] = "dummy"
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import numpy as np  # noqa: E402
import pygame  # noqa: E402
import pytest  # noqa: E402

from bbw_sim.config.display import load_display_config  # noqa: E402
from bbw_sim.display import Phase, Snapshot, visual_angle_rad  # noqa: E402
from bbw_sim.display.renderer import (  # noqa: E402
    MS_TO_KMH,
    Renderer,
    focal_length_px,
    lead_car_width_px,
    needle_angle_rad,
    render_snapshot_png,
)

LEAD_WIDTH_M = 1.8
CFG = load_display_config()


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(CFG, lead_width_m=LEAD_WIDTH_M)


def following(gap_m: float, speed_m_s: float = 27.78, phase: Phase = Phase.FOLLOWING) -> Snapshot:
    return Snapshot(
        t_s=1.0,
        gap_m=gap_m,
        lead_visual_angle_rad=visual_angle_rad(LEAD_WIDTH_M, gap_m),
        speed_m_s=speed_m_s,
        phase=phase,
    )


def pixels(surface: pygame.Surface) -> np.ndarray:
    """(height, width, 3) array."""
    return pygame.surfarray.array3d(surface).transpose(1, 0, 2)


def measured_car_width_px(surface: pygame.Surface) -> int:
    """Widest run of the car-body colour along any row (the body is the car's widest part)."""
    mask = np.all(pixels(surface) == np.array(CFG.colours.car_body), axis=2)
    widths = [np.ptp(row.nonzero()[0]) + 1 for row in mask if row.any()]
    assert widths, "no lead car on screen"
    return max(widths)


def test_focal_length_from_field_of_view() -> None:
    f = focal_length_px(1024, 40.0)
    assert f == pytest.approx(512 / math.tan(math.radians(20)))
    # an object at the edge of the field of view lands on the window's edge
    assert f * math.tan(math.radians(20)) == pytest.approx(512)


@pytest.mark.parametrize("gap_m", [80.0, 55.6, 40.0, 20.0, 12.0])
def test_drawn_width_doubles_when_the_gap_halves(renderer: Renderer, gap_m: float) -> None:
    far = measured_car_width_px(renderer.draw(following(gap_m)))
    near = measured_car_width_px(renderer.draw(following(gap_m / 2)))
    assert abs(near - 2 * far) <= 1, (far, near)
    # and each is the pinhole width focal * w / d, to the pixel
    for d, measured in ((gap_m, far), (gap_m / 2, near)):
        assert abs(measured - renderer.focal_px * LEAD_WIDTH_M / d) <= 1.0


def test_width_formula_is_the_visual_angle(renderer: Renderer) -> None:
    theta = visual_angle_rad(LEAD_WIDTH_M, 25.0)
    expected = renderer.focal_px * 2 * math.tan(theta / 2)
    assert lead_car_width_px(theta, renderer.focal_px) == pytest.approx(expected)
    assert renderer.lead_car_width_px(theta) == pytest.approx(renderer.focal_px * LEAD_WIDTH_M / 25.0)
    assert lead_car_width_px(0.0, 1000.0) == 0.0
    assert lead_car_width_px(math.nan, 1000.0) == 0.0
    assert renderer.lead_car_width_px(math.pi) <= 8 * CFG.window.width_px  # collision: capped


def test_car_sits_on_the_road_lower_when_nearer(renderer: Renderer) -> None:
    def bottom_row(gap: float) -> int:
        mask = np.all(pixels(renderer.draw(following(gap))) == np.array(CFG.colours.car_tyres), axis=2)
        return int(mask.any(axis=1).nonzero()[0].max())

    far, near = bottom_row(60.0), bottom_row(20.0)
    horizon = renderer.horizon_y
    assert horizon < far < near
    # a point on the road at distance d is focal * eye_height / d below the horizon
    for gap, row in ((60.0, far), (20.0, near)):
        assert row + 1 == pytest.approx(horizon + renderer.focal_px * CFG.camera.eye_height_m / gap, abs=1.5)


def test_needle_angle_is_linear_in_speed() -> None:
    sp = CFG.speedometer
    assert math.degrees(needle_angle_rad(0.0, sp)) == pytest.approx(210.0)
    assert math.degrees(needle_angle_rad(100 / MS_TO_KMH, sp)) == pytest.approx(90.0)
    assert math.degrees(needle_angle_rad(200 / MS_TO_KMH, sp)) == pytest.approx(-30.0)
    # 1.2 deg per km/h, clockwise
    a1, a2 = needle_angle_rad(50 / MS_TO_KMH, sp), needle_angle_rad(60 / MS_TO_KMH, sp)
    assert math.degrees(a1 - a2) == pytest.approx(12.0)
    assert needle_angle_rad(-5.0, sp) == needle_angle_rad(0.0, sp)  # clamped
    assert needle_angle_rad(1e3, sp) == needle_angle_rad(200 / MS_TO_KMH, sp)


@pytest.mark.parametrize("kmh", [0.0, 72.0, 100.0, 180.0])
def test_needle_is_drawn_where_the_formula_says(renderer: Renderer, kmh: float) -> None:
    img = pixels(renderer.draw(following(30.0, speed_m_s=kmh / MS_TO_KMH)))
    cx, cy = renderer.dial_centre
    r = renderer.dial_radius

    def colour_at(angle: float, frac: float) -> tuple[int, ...]:
        x = int(round(cx + frac * r * math.cos(angle)))
        y = int(round(cy - frac * r * math.sin(angle)))
        return tuple(int(v) for v in img[y, x])

    needle = tuple(CFG.colours.needle)
    a = renderer.needle_angle_rad(kmh / MS_TO_KMH)
    assert colour_at(a, 0.6) == needle
    assert colour_at(a + math.radians(30), 0.6) != needle  # and not 25 km/h lower


def test_every_phase_draws(renderer: Renderer) -> None:
    for phase in Phase:
        surf = renderer.draw(following(30.0, phase=phase))
        assert surf.get_size() == (CFG.window.width_px, CFG.window.height_px)
    renderer.draw(None)  # nothing published yet
    renderer.draw(Snapshot(gap_m=math.nan, lead_visual_angle_rad=math.nan, speed_m_s=math.inf, phase=Phase.BRAKING))
    renderer.draw(following(0.0, phase=Phase.COLLISION))


def test_rating_screen_hides_the_car_behind_the_prompt(renderer: Renderer) -> None:
    snap = following(15.0, phase=Phase.RATING)
    img = pixels(renderer.draw(snap))
    assert not np.all(img == np.array(CFG.colours.car_body), axis=2).any()  # veiled


def test_the_break_screen_counts_down(renderer: Renderer) -> None:
    """A break's snapshot carries the time left in t_s: the text changes as it runs down."""
    a = pixels(renderer.draw(Snapshot(t_s=125.0, phase=Phase.BREAK)))
    b = pixels(renderer.draw(Snapshot(t_s=64.0, phase=Phase.BREAK)))
    plain = pixels(renderer.draw(Snapshot(phase=Phase.BREAK)))
    assert not np.array_equal(a, b) and not np.array_equal(a, plain)
    assert CFG.texts.break_left.format(minutes=2, seconds=5) == "2:05 left"


def test_estop_indicator(renderer: Renderer) -> None:
    red = np.array(CFG.colours.estop)

    def red_fraction_of_top_row(**kw) -> float:
        img = pixels(renderer.draw(following(30.0)._replace(**kw.pop("snap", {})), **kw))
        return float(np.all(img[5] == red, axis=1).mean())

    assert red_fraction_of_top_row() == 0.0
    assert red_fraction_of_top_row(estop_requested=True) > 0.5
    assert red_fraction_of_top_row(snap={"estop": True}) > 0.5


def test_render_single_snapshot_png(tmp_path) -> None:
    out = render_snapshot_png(following(20.0, 20.0, Phase.BRAKING), tmp_path / "shot" / "braking.png")
    loaded = pygame.image.load(str(out))
    assert loaded.get_size() == (CFG.window.width_px, CFG.window.height_px)


def test_lead_width_must_be_positive() -> None:
    with pytest.raises(ValueError):
        Renderer(CFG, lead_width_m=0.0)
