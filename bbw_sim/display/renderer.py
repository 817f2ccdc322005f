"""Drawing the subject's screen from a :class:`~.snapshot.Snapshot` (pygame, no window needed).

What the subject sees (paper sec. 4.1 and 4.3):

* a road to the horizon and the **lead car** seen from behind, drawn through a
  pinhole camera at the driver's eye.  Its on-screen width follows the visual
  angle in the snapshot,

      width_px = focal_px * 2 tan(theta / 2),   focal_px = (window_width_px / 2) / tan(fov / 2),

  which for theta = 2 atan(w / 2d) is focal_px * w / d: the drawn width doubles
  when the gap halves.  The car's bottom edge sits on the road at the same
  distance (eye height / width ratio), so size and height-in-the-field agree;
* a **speedometer**: dial, needle and the speed in km/h.  The needle angle is
  linear in speed (:func:`needle_angle_rad`);
* the **rating prompt** after each braking situation: the five responses on keys 1-5;
* text screens for IDLE, BREAK and END, a PRACTICE banner, a COLLISION overlay,
  an optional message banner and the **E-stop indicator** (on every screen).

The ABS state is *not* shown by default (``show_abs_lamp: false``): in the
paper the ABS cue reaches the subject only through the pedal.

Angles are in the mathematical sense (counter-clockwise from 3 o'clock, screen
y pointing down is handled when drawing).  All drawing is flat-coloured without
antialiasing, so tests can measure the car by its body colour.
"""

from __future__ import annotations

import math
from pathlib import Path

import pygame

from ..config.display import DisplayConfig, SpeedometerConfig, default_lead_width_m, load_display_config
from .channels import RESPONSES
from .snapshot import Phase, Snapshot

__all__ = [
    "MS_TO_KMH",
    "focal_length_px",
    "lead_car_width_px",
    "needle_angle_rad",
    "Renderer",
    "render_snapshot_png",
]

MS_TO_KMH = 3.6
"""km/h per m/s."""

_MAX_WIDTH_WINDOWS = 8.0
"""The lead car is drawn at most this many window widths wide (a collision gives theta -> pi)."""

# Rear-view proportions of the lead car, as fractions of its drawn height (rows,
# from the top) and width (columns).  Appearance only: no physics depends on them.
_CABIN_ROWS = (0.0, 0.42)
_CABIN_TOP_WIDTH, _CABIN_BOTTOM_WIDTH = 0.66, 0.90
_WINDOW_ROWS = (0.07, 0.38)
_WINDOW_TOP_WIDTH, _WINDOW_BOTTOM_WIDTH = 0.54, 0.80
_BODY_ROWS = (0.40, 0.84)
_LIGHT_ROWS, _LIGHT_INSET, _LIGHT_WIDTH = (0.48, 0.60), 0.04, 0.18
_PLATE_ROWS, _PLATE_WIDTH = (0.58, 0.70), 0.26
_BUMPER_ROWS = (0.72, 0.84)
_TYRE_ROWS, _TYRE_INSET, _TYRE_WIDTH = (0.84, 1.0), 0.06, 0.16

# Speedometer proportions, as fractions of the dial radius.
_TICK_OUTER, _TICK_MAJOR_INNER, _TICK_MINOR_INNER = 0.93, 0.80, 0.87
_LABEL_RADIUS, _LABEL_SIZE = 0.66, 0.19
_NEEDLE_LENGTH, _HUB_RADIUS = 0.86, 0.09
_DIGITS_Y, _DIGITS_SIZE, _UNIT_Y, _UNIT_SIZE = 0.45, 0.36, 0.74, 0.17

# Text sizes, as fractions of the window height.
_TITLE_SIZE, _BODY_SIZE, _SMALL_SIZE = 0.075, 0.048, 0.030


# --------------------------------------------------------------------------- pure geometry
def focal_length_px(window_width_px: float, horizontal_fov_deg: float) -> float:
    """Pinhole focal length in pixels: (width / 2) / tan(fov / 2)."""
    return 0.5 * window_width_px / math.tan(math.radians(horizontal_fov_deg) / 2.0)


def lead_car_width_px(theta_rad: float, focal_px: float) -> float:
    """On-screen width of an object subtending ``theta_rad``: focal_px * 2 tan(theta / 2).

    Non-finite or non-positive angles give 0 (nothing drawn); angles near pi
    (collision, gap <= 0) are capped by the caller's clipping.
    """
    if not (theta_rad > 0.0 and math.isfinite(theta_rad)):
        return 0.0
    theta = min(theta_rad, math.pi * 0.999)
    return focal_px * 2.0 * math.tan(theta / 2.0)


def needle_angle_rad(speed_m_s: float, dial: SpeedometerConfig) -> float:
    """Needle angle for ``speed_m_s`` (counter-clockwise from 3 o'clock, radians).

    Linear in speed: ``90 deg + sweep/2 - sweep * (v_kmh - min_kmh) / (max_kmh - min_kmh)``
    with v_kmh = 3.6 * speed clamped to [min_kmh, max_kmh].  With the default
    0..200 km/h over 240 deg: 0 km/h at 210 deg (7 o'clock), 100 km/h at 90 deg
    (straight up), 200 km/h at -30 deg (5 o'clock); 1 km/h = 1.2 deg clockwise.
    """
    kmh = speed_m_s * MS_TO_KMH if math.isfinite(speed_m_s) else dial.min_kmh
    kmh = min(max(kmh, dial.min_kmh), dial.max_kmh)
    frac = (kmh - dial.min_kmh) / (dial.max_kmh - dial.min_kmh)
    return math.radians(90.0 + dial.sweep_deg / 2.0 - dial.sweep_deg * frac)


def _polar(cx: float, cy: float, r: float, angle: float) -> tuple[float, float]:
    """Screen point at radius ``r`` and math angle ``angle`` around (cx, cy)."""
    return cx + r * math.cos(angle), cy - r * math.sin(angle)


# --------------------------------------------------------------------------- renderer
class Renderer:
    """Draws one frame from a snapshot onto a pygame Surface.

    Works without a display (``pygame.display`` need not be initialised); only
    ``pygame.font`` is initialised here.

    >>> r = Renderer(load_display_config(), lead_width_m=1.8)
    >>> surface = r.draw(Snapshot(gap_m=20.0, lead_visual_angle_rad=0.09, speed_m_s=20.0,
    ...                           phase=Phase.BRAKING))
    """

    def __init__(self, cfg: DisplayConfig | None = None, lead_width_m: float | None = None) -> None:
        if lead_width_m is None:
            lead_width_m = default_lead_width_m()
        if not (lead_width_m > 0 and math.isfinite(lead_width_m)):
            raise ValueError(f"lead_width_m must be a positive number of metres, got {lead_width_m!r}")
        self.cfg = cfg if cfg is not None else load_display_config()
        self.lead_width_m = float(lead_width_m)
        self.size = (self.cfg.window.width_px, self.cfg.window.height_px)
        w, h = self.size
        self.focal_px = focal_length_px(w, self.cfg.camera.horizontal_fov_deg)
        self.horizon_y = self.cfg.camera.horizon_fraction * h
        self.dashboard_y = (1.0 - self.cfg.dashboard_fraction) * h
        sp = self.cfg.speedometer
        self.dial_centre = (sp.centre_x_fraction * w, sp.centre_y_fraction * h)
        self.dial_radius = sp.radius_fraction * h
        pygame.font.init()
        self._font_cache: dict[int, pygame.font.Font] = {}
        self._background = self._make_background()
        self._dial = self._make_dial()

    # ---------------------------------------------------------------- public geometry
    def lead_car_width_px(self, theta_rad: float) -> float:
        """Drawn width of the lead car for visual angle ``theta_rad`` (before rounding)."""
        return min(lead_car_width_px(theta_rad, self.focal_px), _MAX_WIDTH_WINDOWS * self.size[0])

    def needle_angle_rad(self, speed_m_s: float) -> float:
        """Needle angle for ``speed_m_s`` with this renderer's dial (see :func:`needle_angle_rad`)."""
        return needle_angle_rad(speed_m_s, self.cfg.speedometer)

    def new_surface(self) -> pygame.Surface:
        """A blank Surface of the configured window size."""
        return pygame.Surface(self.size)

    # ---------------------------------------------------------------- frame
    def draw(
        self, snap: Snapshot | None, surface: pygame.Surface | None = None, *, estop_requested: bool = False
    ) -> pygame.Surface:
        """Draw the screen for ``snap`` (``None``: nothing published yet) and return the surface.

        ``estop_requested`` is the display's own E-stop request, shown until the
        control loop acknowledges it through ``snap.estop``.
        """
        if surface is None:
            surface = self.new_surface()
        if snap is None:
            snap = Snapshot()
        phase = snap.phase
        texts = self.cfg.texts
        if phase in (Phase.IDLE, Phase.BREAK, Phase.END):
            body = {Phase.IDLE: texts.idle, Phase.BREAK: texts.break_, Phase.END: texts.end}[phase]
            if phase == Phase.BREAK and snap.t_s > 0.0:  # a break's t_s is the time left
                left = int(math.ceil(snap.t_s))
                body = f"{body} {texts.break_left.format(minutes=left // 60, seconds=left % 60)}"
            self._text_screen(surface, body)
        else:
            self._scene(surface, snap)
            if phase == Phase.COLLISION:
                self._collision(surface)
            elif phase == Phase.RATING:
                self._rating(surface)
        banners: list[tuple[str, tuple[int, int, int]]] = []
        if snap.estop or estop_requested:
            banners.append((texts.estop if snap.estop else texts.estop_requested, self.cfg.colours.estop))
        if phase == Phase.PRACTICE:
            banners.append((texts.practice, self.cfg.colours.panel))
        message = self.cfg.messages.get(snap.message)
        if message:
            banners.append((message, self.cfg.colours.panel))
        self._banners(surface, banners)
        if snap.estop or estop_requested:
            pygame.draw.rect(surface, self.cfg.colours.estop, surface.get_rect(), max(4, self.size[1] // 80))
        self._corner_texts(surface, snap)
        return surface

    # ---------------------------------------------------------------- pieces
    def _font(self, size_px: float) -> pygame.font.Font:
        size = max(8, int(round(size_px)))
        font = self._font_cache.get(size)
        if font is None:
            font = self._font_cache[size] = pygame.font.Font(None, size)
        return font

    def _text(self, surface: pygame.Surface, text: str, size_px: float, colour, centre: tuple[float, float]) -> None:
        img = self._font(size_px).render(text, True, colour)
        surface.blit(img, img.get_rect(center=(int(centre[0]), int(centre[1]))))

    def _wrap(self, text: str, size_px: float, max_width_px: float) -> list[str]:
        font = self._font(size_px)
        lines: list[str] = []
        for paragraph in text.split("\n"):
            line = ""
            for word in paragraph.split():
                trial = f"{line} {word}".strip()
                if line and font.size(trial)[0] > max_width_px:
                    lines.append(line)
                    line = word
                else:
                    line = trial
            lines.append(line)
        return lines

    def _make_background(self) -> pygame.Surface:
        """Sky, ground and the lane in perspective (static: no motion cue but the lead car)."""
        c = self.cfg.colours
        w, h = self.size
        bg = pygame.Surface(self.size)
        hy, dy = self.horizon_y, self.dashboard_y
        bg.fill(c.sky, pygame.Rect(0, 0, w, math.ceil(hy)))
        bg.fill(c.ground, pygame.Rect(0, int(hy), w, h - int(hy)))
        cx = w / 2.0
        # a point x metres to the side of the eye projects at dx_px = x * (y - horizon) / eye_height
        scale = (dy - hy) / self.cfg.camera.eye_height_m
        half_lane = self.cfg.road.lane_width_m / 2.0
        line = self.cfg.road.edge_line_width_m
        outer = half_lane + line / 2.0
        pygame.draw.polygon(bg, c.road, [(cx, hy), (cx - outer * scale, dy), (cx + outer * scale, dy)])
        for side in (-1.0, 1.0):
            a, b = side * (half_lane - line / 2.0), side * (half_lane + line / 2.0)
            pygame.draw.polygon(bg, c.road_line, [(cx, hy), (cx + a * scale, dy), (cx + b * scale, dy)])
        bg.fill(c.dashboard, pygame.Rect(0, int(dy), w, h - int(dy)))
        return bg

    def _make_dial(self) -> pygame.Surface:
        """The static part of the speedometer: face, ring, ticks and labels."""
        c = self.cfg.colours
        sp = self.cfg.speedometer
        r = self.dial_radius
        side = int(math.ceil(2 * r)) + 4
        dial = pygame.Surface((side, side), pygame.SRCALPHA)
        cx = cy = side / 2.0
        pygame.draw.circle(dial, c.dial_face, (cx, cy), r)
        pygame.draw.circle(dial, c.dial_ring, (cx, cy), r, max(2, int(r / 30)))
        n_minor = int(round((sp.max_kmh - sp.min_kmh) / sp.minor_tick_kmh))
        for i in range(n_minor + 1):
            kmh = min(sp.min_kmh + i * sp.minor_tick_kmh, sp.max_kmh)
            a = needle_angle_rad(kmh / MS_TO_KMH, sp)
            ratio = (kmh - sp.min_kmh) / sp.major_tick_kmh
            major = abs(ratio - round(ratio)) < 1e-6
            inner = _TICK_MAJOR_INNER if major else _TICK_MINOR_INNER
            pygame.draw.line(
                dial,
                c.dial_ring,
                _polar(cx, cy, inner * r, a),
                _polar(cx, cy, _TICK_OUTER * r, a),
                max(2, int(r / 35)) if major else 1,
            )
            if major:
                self._text(dial, f"{kmh:.0f}", _LABEL_SIZE * r, c.dial_text, _polar(cx, cy, _LABEL_RADIUS * r, a))
        return dial

    def _lead_car(self, surface: pygame.Surface, theta_rad: float) -> None:
        width = self.lead_car_width_px(theta_rad)
        wi = int(round(width))
        if wi < 1:
            return
        c = self.cfg.colours
        left = int(round(self.size[0] / 2.0 - width / 2.0))
        # bottom on the road at the distance the angle implies: y = horizon + focal * eye / d
        bottom = self.horizon_y + width * self.cfg.camera.eye_height_m / self.lead_width_m
        height = width * self.cfg.lead_car.height_m / self.lead_width_m
        top = bottom - height

        def row(f: float) -> int:
            return int(round(top + f * height))

        def rect(rows: tuple[float, float], x0: float, frac_w: float) -> pygame.Rect:
            return pygame.Rect(
                left + int(round(x0 * wi)),
                row(rows[0]),
                max(1, int(round(frac_w * wi))),
                max(1, row(rows[1]) - row(rows[0])),
            )

        if wi < self.cfg.lead_car.min_detail_width_px:
            surface.fill(c.car_body, pygame.Rect(left, row(0.0), wi, max(1, row(_BODY_ROWS[1]) - row(0.0))))
            return

        cx = left + wi / 2.0

        def trapezoid(rows: tuple[float, float], top_w: float, bottom_w: float) -> list[tuple[float, float]]:
            y0, y1 = row(rows[0]), row(rows[1])
            return [
                (cx - top_w * wi / 2, y0),
                (cx + top_w * wi / 2, y0),
                (cx + bottom_w * wi / 2, y1),
                (cx - bottom_w * wi / 2, y1),
            ]

        pygame.draw.polygon(surface, c.car_body, trapezoid(_CABIN_ROWS, _CABIN_TOP_WIDTH, _CABIN_BOTTOM_WIDTH))
        pygame.draw.polygon(surface, c.car_window, trapezoid(_WINDOW_ROWS, _WINDOW_TOP_WIDTH, _WINDOW_BOTTOM_WIDTH))
        for x0 in (_TYRE_INSET, 1.0 - _TYRE_INSET - _TYRE_WIDTH):
            surface.fill(c.car_tyres, rect(_TYRE_ROWS, x0, _TYRE_WIDTH))
        surface.fill(c.car_body, pygame.Rect(left, row(_BODY_ROWS[0]), wi, row(_BODY_ROWS[1]) - row(_BODY_ROWS[0])))
        surface.fill(
            c.car_bumper, pygame.Rect(left, row(_BUMPER_ROWS[0]), wi, row(_BUMPER_ROWS[1]) - row(_BUMPER_ROWS[0]))
        )
        for x0 in (_LIGHT_INSET, 1.0 - _LIGHT_INSET - _LIGHT_WIDTH):
            surface.fill(c.car_lights, rect(_LIGHT_ROWS, x0, _LIGHT_WIDTH))
        surface.fill(c.car_plate, rect(_PLATE_ROWS, 0.5 - _PLATE_WIDTH / 2, _PLATE_WIDTH))

    def _speedometer(self, surface: pygame.Surface, speed_m_s: float) -> None:
        c = self.cfg.colours
        cx, cy = self.dial_centre
        r = self.dial_radius
        surface.blit(self._dial, self._dial.get_rect(center=(int(round(cx)), int(round(cy)))))
        kmh = max(0.0, speed_m_s * MS_TO_KMH) if math.isfinite(speed_m_s) else 0.0
        self._text(surface, f"{kmh:.0f}", _DIGITS_SIZE * r, c.dial_text, (cx, cy + _DIGITS_Y * r))
        self._text(surface, "km/h", _UNIT_SIZE * r, c.dial_text, (cx, cy + _UNIT_Y * r))
        a = self.needle_angle_rad(speed_m_s)
        pygame.draw.line(surface, c.needle, (cx, cy), _polar(cx, cy, _NEEDLE_LENGTH * r, a), max(3, int(r / 22)))
        pygame.draw.circle(surface, c.dial_ring, (cx, cy), _HUB_RADIUS * r)

    def _scene(self, surface: pygame.Surface, snap: Snapshot) -> None:
        surface.blit(self._background, (0, 0))
        self._lead_car(surface, snap.lead_visual_angle_rad)
        c = self.cfg.colours
        surface.fill(
            c.dashboard, pygame.Rect(0, int(self.dashboard_y), self.size[0], self.size[1] - int(self.dashboard_y))
        )
        self._speedometer(surface, snap.speed_m_s)
        if self.cfg.show_abs_lamp and snap.abs_active:
            cx, cy = self.dial_centre
            self._text(surface, "ABS", _BODY_SIZE * self.size[1], c.car_lights, (cx - 1.8 * self.dial_radius, cy))

    def _text_screen(self, surface: pygame.Surface, body: str) -> None:
        w, h = self.size
        surface.fill(self.cfg.colours.panel)
        lines = self._wrap(body, _TITLE_SIZE * h, 0.85 * w)
        step = 1.25 * _TITLE_SIZE * h
        y0 = h / 2.0 - step * (len(lines) - 1) / 2.0
        for i, line in enumerate(lines):
            self._text(surface, line, _TITLE_SIZE * h, self.cfg.colours.text, (w / 2.0, y0 + i * step))

    def _collision(self, surface: pygame.Surface) -> None:
        w, h = self.size
        veil = pygame.Surface(self.size, pygame.SRCALPHA)
        veil.fill((*self.cfg.colours.collision, 90))
        surface.blit(veil, (0, 0))
        self._text(surface, self.cfg.texts.collision, 2.0 * _TITLE_SIZE * h, self.cfg.colours.text, (w / 2.0, 0.3 * h))

    def _rating(self, surface: pygame.Surface) -> None:
        """The five responses of sec. 4.3 as a left-to-right scale, key n above response n."""
        c = self.cfg.colours
        w, h = self.size
        veil = pygame.Surface(self.size, pygame.SRCALPHA)
        veil.fill((0, 0, 0, 140))
        surface.blit(veil, (0, 0))
        panel = pygame.Rect(int(0.04 * w), int(0.18 * h), int(0.92 * w), int(0.50 * h))
        surface.fill(c.panel, panel)
        pygame.draw.rect(surface, c.dial_ring, panel, 2)
        self._text(surface, self.cfg.texts.rating_question, _BODY_SIZE * h, c.text, (w / 2.0, panel.top + 0.07 * h))
        n = len(RESPONSES)
        gap = 0.015 * w
        box_w = (panel.width - (n + 1) * gap) / n
        box_top, box_h = panel.top + 0.14 * h, 0.31 * h
        labels = [r.label[0].upper() + r.label[1:] for r in RESPONSES]
        longest = max((word for label in labels for word in label.split()), key=lambda s: self._font(100).size(s)[0])
        label_size = _BODY_SIZE * h
        while label_size > 8 and self._font(label_size).size(longest)[0] > 0.9 * box_w:
            label_size -= 1
        for i, label in enumerate(labels):
            x0 = panel.left + gap + i * (box_w + gap)
            box = pygame.Rect(int(x0), int(box_top), int(box_w), int(box_h))
            pygame.draw.rect(surface, c.dial_ring, box, 2)
            self._text(surface, str(i + 1), 1.6 * _TITLE_SIZE * h, c.text, (box.centerx, box.top + 0.08 * h))
            for j, line in enumerate(self._wrap(label, label_size, 0.9 * box_w)):
                self._text(surface, line, label_size, c.text, (box.centerx, box.top + 0.19 * h + 1.3 * label_size * j))

    def _banners(self, surface: pygame.Surface, banners: list[tuple[str, tuple[int, int, int]]]) -> None:
        w, h = self.size
        y = 0.0
        bar_h = 1.6 * _BODY_SIZE * h
        for text, colour in banners:
            surface.fill(colour, pygame.Rect(0, int(y), w, int(bar_h)))
            self._text(surface, text, _BODY_SIZE * h, self.cfg.colours.text, (w / 2.0, y + bar_h / 2.0))
            y += bar_h

    def _corner_texts(self, surface: pygame.Surface, snap: Snapshot) -> None:
        w, h = self.size
        small = self._font(_SMALL_SIZE * h)
        colour = self.cfg.colours.dial_ring
        hint = small.render(self.cfg.texts.estop_hint, True, colour)
        surface.blit(hint, hint.get_rect(bottomleft=(int(0.015 * w), int(h - 0.015 * h))))
        if self.cfg.show_trial_number and snap.trial > 0:
            img = small.render(f"trial {snap.trial}", True, colour)
            surface.blit(img, img.get_rect(bottomright=(int(w - 0.015 * w), int(h - 0.015 * h))))


def render_snapshot_png(
    snap: Snapshot,
    path: str | Path,
    cfg: DisplayConfig | None = None,
    lead_width_m: float | None = None,
    *,
    estop_requested: bool = False,
) -> Path:
    """Render one snapshot to a PNG file (README screenshots, replay re-rendering); returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    surface = Renderer(cfg, lead_width_m).draw(snap, estop_requested=estop_requested)
    pygame.image.save(surface, str(out))
    return out
