"""``bbw-sim surface``: the impedance surface F(x, dx/dt) of a pedal feel, like the paper's Fig. 5.

Sec. 2.1.3: once the model parameters are identified, the pedal's impedance is a surface over
stroke and stroke rate, and the measured points lie on it.  The sources name what to draw:

* ``FEEL.yaml`` (a file ending in .yaml or .yml): a feel written by ``bbw-sim fit``, checked by
  the pedal.yaml schema in use;
* ``pedal:NAME``: the feel NAME of the pedal.yaml in use (the packaged one, or ``--config-dir``'s),
  e.g. ``pedal:booster``;
* LOGs (trial folders or CSV files): their points (:func:`.fit.load_points`'s rows) are drawn on
  the surface.  Without a FEEL the logs are fitted first (``--feel linear|booster``) and the fit is
  drawn; with one, the feel is drawn as it is and its RMS and R^2 against the points are given.

At most :data:`MAX_DRAWN_POINTS` points are drawn, spread over the (x, dx/dt, F) space
(:func:`drawn_indices`: a 60 s trial holds 60 000 rows, most of them a held pedal); the fit uses
them all.  The surface spans the points' stroke and rate
(or, without logs, the feel's stroke domain and :data:`DEFAULT_RATE_RANGE_M_S`).  With points, a
second panel sets the feel's force against the measured one.  Drawn with matplotlib's Agg
backend: no screen needed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import UserError
from ..models.pedal_feel import BoosterFeel, LinearFeel, Surface, surface_from_config
from .fit import (
    DEFAULT_NAME,
    FEEL_SUFFIXES,
    MM_PER_M,
    CheckFeels,
    FeelFit,
    Points,
    feel_statistics,
    fit_points,
    load_points,
)

FEEL_PREFIX = "pedal:"
FIGURE_SUFFIXES = (".png", ".svg", ".pdf")
#: Points drawn at most (the rest are left out of the picture, not of the fit).
MAX_DRAWN_POINTS = 2000
#: Cells per axis of the (x, dx/dt, F) box that spreads the drawn points (:func:`drawn_indices`).
DRAW_CELLS_PER_AXIS = 24
#: Grid lines of the surface per axis.
GRID_POINTS = 25
#: m/s, the stroke rates drawn without logs: pedal applications of sec. 2.1's experiments
#: (release at up to 0.5 m/s, an emergency application at up to 1.5 m/s).
DEFAULT_RATE_RANGE_M_S = (-0.5, 1.5)
#: m/s, the smallest rate span drawn (points all at one rate, e.g. a held pedal, still get a surface).
MIN_RATE_SPAN_M_S = 0.1
#: m, the smallest stroke span drawn.
MIN_STROKE_SPAN_M = 0.005
FIGURE_SIZE_IN = (13.0, 5.5)
FIGURE_SIZE_ALONE_IN = (7.5, 6.0)
FIGURE_DPI = 110
VIEW_ELEVATION_DEG = 22.0
VIEW_AZIMUTH_DEG = -130.0
SURFACE_ALPHA = 0.45
WIRE_WIDTH = 0.3
POINT_SIZE = 14.0
POINT_SIZE_2D = 4.0
POINT_ALPHA = 0.6
TITLE_FONT = 10
LEGEND_FONT = 8
GRID_ALPHA = 0.3
IDENTITY_WIDTH = 1.0
KINDS_SHOWN = {"linear_eq10": "eq. 10", "booster_eq8": "eq. 8", "table": "table"}


@dataclass(frozen=True)
class SurfaceOutcome:
    """What ``bbw-sim surface`` drew: the figure, the feel (and its fit, if the logs were fitted first),
    how many points there were and how many were drawn, and the feel's RMS and R^2 on them."""

    path: Path
    label: str
    fit: FeelFit | None = None
    points_total: int = 0
    points_drawn: int = 0
    rms_n: float = math.nan
    r_squared: float = math.nan
    notes: tuple[str, ...] = ()

    def summary(self) -> str:
        what = f"wrote {self.path}: the impedance surface of {self.label}"
        if self.points_total:
            what += (
                f" with {self.points_drawn} of {self.points_total} measured points "
                f"(residual RMS {self.rms_n:.4g} N, R^2 {self.r_squared:.6f})"
            )
        return what


def is_feel_source(text: str) -> bool:
    return text.startswith(FEEL_PREFIX) or Path(text).suffix.lower() in FEEL_SUFFIXES


def resolve_feel(text: str, pedal: Any, pedal_path: Path, check_feels: CheckFeels) -> tuple[Any, str]:
    """(the feel's config entry, a label) of ``pedal:NAME`` or a FEEL.yaml."""
    if text.startswith(FEEL_PREFIX):
        name = text[len(FEEL_PREFIX) :]
        if name not in pedal.feels:
            raise UserError(f"unknown feel {name!r} in {pedal_path}; known: {', '.join(sorted(pedal.feels))}")
        cfg = pedal.feels[name]
        return cfg, f"pedal.yaml feel '{name}' ({KINDS_SHOWN.get(cfg.kind, cfg.kind)})"
    path = Path(text)
    if not path.is_file():
        raise UserError(f"{path}: no such feel file" + (" (it is a folder)" if path.is_dir() else ""))
    feels = check_feels(path, None)
    if len(feels) != 1:
        raise UserError(
            f"{path}: holds {len(feels)} feels ({', '.join(sorted(feels)) or 'none'}); a FEEL file "
            f"holds one, as bbw-sim fit writes it"
        )
    ((name, cfg),) = feels.items()
    return cfg, f"feel '{name}' of {path} ({KINDS_SHOWN.get(cfg.kind, cfg.kind)})"


def surface_of_fit(feel: FeelFit) -> Surface:
    p = feel.fit.params
    return LinearFeel(float(p[0]), float(p[1])) if feel.kind == "linear" else BoosterFeel(*map(float, p))


def forces(surface: Surface, x: np.ndarray, xd: np.ndarray) -> np.ndarray:
    """The surface's force over arrays of stroke and rate."""
    return np.vectorize(surface.force, otypes=[float])(x, xd)


def drawn_indices(x: np.ndarray, xd: np.ndarray, f: np.ndarray, most: int = MAX_DRAWN_POINTS) -> np.ndarray:
    """At most ``most`` of the rows (in log order), spread over the (x, dx/dt, F) space.

    The box the points span is cut into DRAW_CELLS_PER_AXIS^3 cells, and every occupied cell gets
    the same quota q of drawn rows (all of its rows if it has fewer), evenly spaced in log order
    within the cell, with q as large as the budget allows: a quick press (a few hundred rows
    crossing many cells) is drawn as fully as a long hold (thousands of rows in a few cells)."""
    n = x.size
    if n <= most:
        return np.arange(n)
    cells = np.zeros(n, dtype=np.int64)
    for a in (x, xd, f):
        span = float(a.max() - a.min())
        k = (
            np.floor((a - a.min()) / span * DRAW_CELLS_PER_AXIS).astype(np.int64)
            if span > 0.0
            else np.zeros(n, dtype=np.int64)
        )
        cells = cells * (DRAW_CELLS_PER_AXIS + 1) + np.clip(k, 0, DRAW_CELLS_PER_AXIS)
    order = np.argsort(cells, kind="stable")  # by cell, in log order within each
    _, start, inverse, counts = np.unique(cells[order], return_index=True, return_inverse=True, return_counts=True)
    if counts.size >= most:  # more cells than points to draw: the first row of every k-th cell
        firsts = np.sort(order[start])
        return firsts[np.unique(np.linspace(0, firsts.size - 1, most).round().astype(int))]
    lo, hi = 1, int(counts.max())  # the largest quota q with sum(min(count, q)) <= most
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if int(np.minimum(counts, mid).sum()) <= most else (lo, mid - 1)
    rank = np.arange(n) - start[inverse]
    count = counts[inverse]
    step = (rank * lo) // count
    picked = (rank == 0) | (step != ((rank - 1) * lo) // count)
    return np.sort(order[picked])


def _span(lo: float, hi: float, least: float) -> tuple[float, float]:
    if hi - lo >= least:
        return lo, hi
    mid = (lo + hi) / 2.0
    return mid - least / 2.0, mid + least / 2.0


def draw_surface(
    sources: Sequence[str],
    out: Path,
    *,
    feel: str | None = None,
    force: str = "auto",
    pedal: Any,
    pedal_path: Path,
    check_feels: CheckFeels,
) -> SurfaceOutcome:
    """``bbw-sim surface``: draw a feel's impedance surface, with the logs' points (module docstring)."""
    out = Path(out)
    if out.suffix.lower() not in FIGURE_SUFFIXES:
        raise UserError(f"--out {out}: a figure ends in {', '.join(FIGURE_SUFFIXES)}")
    if out.exists() or out.is_symlink():
        raise UserError(f"{out} already exists and is never overwritten: choose another --out")
    feel_sources = [s for s in sources if is_feel_source(s)]
    logs = [Path(s) for s in sources if not is_feel_source(s)]
    if len(feel_sources) > 1:
        raise UserError(f"more than one feel to draw ({', '.join(feel_sources)}): give one FEEL, and LOGs")
    if feel_sources and feel is not None:
        raise UserError(f"--feel {feel} fits the logs, but {feel_sources[0]} is the feel to draw: give one of them")
    if not feel_sources and not logs:
        raise UserError("nothing to draw: give a FEEL (FEEL.yaml or pedal:NAME) or LOGs")
    if not feel_sources and feel is None:
        raise UserError(
            "surface LOG... fits the logs first: say which feel with --feel linear|booster, "
            "or give a FEEL to draw (FEEL.yaml or pedal:NAME)"
        )
    max_stroke = float(pedal.max_stroke_m)
    points: Points | None = load_points(logs, force, max_stroke_m=max_stroke) if logs else None
    fitted: FeelFit | None = None
    if feel_sources:
        cfg, label = resolve_feel(feel_sources[0], pedal, pedal_path, check_feels)
        surface = surface_from_config(cfg)
    else:
        assert points is not None and feel is not None
        fitted = fit_points(points, feel, max_stroke_m=max_stroke, name=DEFAULT_NAME)
        surface = surface_of_fit(fitted)
        label = (
            f"the {feel} fit ({KINDS_SHOWN['linear_eq10' if feel == 'linear' else 'booster_eq8']}) of {points.where}"
        )
    if points is not None and points.x.size == 0:
        raise UserError(f"{points.where}: no row shows the pedal pressed ({points.selection}): nothing to draw")
    rms = r2 = math.nan
    idx = np.arange(0)
    model = np.zeros(0)
    if points is not None:
        model = forces(surface, points.x, points.xd)
        rms, r2 = feel_statistics(model, points.force)
        idx = drawn_indices(points.x, points.xd, points.force)
    _draw(out, surface, label, points, idx, model, rms, r2, max_stroke)
    return SurfaceOutcome(
        out,
        label,
        fitted,
        0 if points is None else int(points.x.size),
        int(idx.size),
        rms,
        r2,
        () if points is None else points.notes,
    )


def _draw(
    out: Path,
    surface: Surface,
    label: str,
    points: Points | None,
    idx: np.ndarray,
    model: np.ndarray,
    rms: float,
    r2: float,
    max_stroke_m: float,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if points is not None:
        x0, x1 = _span(float(points.x.min()), float(points.x.max()), MIN_STROKE_SPAN_M)
        v0, v1 = _span(float(points.xd.min()), float(points.xd.max()), MIN_RATE_SPAN_M_S)
        x0, x1 = max(x0, 0.0), min(x1, max_stroke_m)
    else:
        (x0, x1), (v0, v1) = (0.0, max_stroke_m), DEFAULT_RATE_RANGE_M_S
    xs, vs = np.meshgrid(np.linspace(x0, x1, GRID_POINTS), np.linspace(v0, v1, GRID_POINTS))
    fz = forces(surface, xs, vs)
    fig = plt.figure(
        figsize=FIGURE_SIZE_IN if points is not None else FIGURE_SIZE_ALONE_IN, dpi=FIGURE_DPI, constrained_layout=True
    )
    ax = fig.add_subplot(1, 2 if points is not None else 1, 1, projection="3d")
    ax.plot_surface(xs * MM_PER_M, vs, fz, cmap="viridis", alpha=SURFACE_ALPHA, linewidth=0, antialiased=True)
    ax.plot_wireframe(xs * MM_PER_M, vs, fz, color="k", linewidth=WIRE_WIDTH, label="impedance surface (model)")
    if points is not None:
        ax.scatter(
            points.x[idx] * MM_PER_M,
            points.xd[idx],
            points.force[idx],
            marker="*",
            s=POINT_SIZE,
            color="crimson",
            depthshade=False,
            label=f"measured ({points.force_column})",
        )
    ax.set_xlabel("stroke x (mm)")
    ax.set_ylabel("stroke rate dx/dt (m/s)")
    ax.set_zlabel("pedal force F (N)")
    ax.view_init(elev=VIEW_ELEVATION_DEG, azim=VIEW_AZIMUTH_DEG)
    ax.legend(loc="upper left", fontsize=LEGEND_FONT)
    ax.set_title(f"impedance surface: {label}", fontsize=TITLE_FONT, wrap=True)
    if points is not None:
        a2 = fig.add_subplot(1, 2, 2)
        a2.scatter(model[idx], points.force[idx], s=POINT_SIZE_2D, alpha=POINT_ALPHA, color="crimson")
        lo = float(min(model[idx].min(), points.force[idx].min()))
        hi = float(max(model[idx].max(), points.force[idx].max()))
        a2.plot([lo, hi], [lo, hi], "k--", linewidth=IDENTITY_WIDTH, label="F measured = F model")
        a2.set_xlabel("F(x, dx/dt) of the feel (N)")
        a2.set_ylabel(f"measured force, {points.force_column} (N)")
        a2.set_title(
            f"{points.x.size} points ({idx.size} drawn): residual RMS {rms:.3g} N, R^2 {r2:.5f}", fontsize=TITLE_FONT
        )
        a2.legend(loc="upper left", fontsize=LEGEND_FONT)
        a2.grid(True, alpha=GRID_ALPHA)
    try:
        fig.savefig(out)
    except OSError as exc:
        raise UserError(f"cannot write {out}: {exc.strerror or exc}") from None
    finally:
        plt.close(fig)
