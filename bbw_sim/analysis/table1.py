"""Table 1's statistics (sec. 4.4): per model, dry against wet/icy, of the phase-plane characteristics.

"The mean values and the associated 95 % confidence intervals of the means (using Student's
t-distribution) ... Using an unpaired, two-tailed Student's t-test, the significance of changes
in the phase plane plots for different road conditions were evaluated."  :func:`mean_ci` and
:func:`compare` are exactly that (scipy's ``stats.t`` and ``stats.ttest_ind`` with equal
variances, Student's, not Welch's); :func:`table1` applies them to trial records (dicts with
``model``, ``road`` and the three characteristics of :mod:`.phaseplane`), per group.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats

#: Confidence level of Table 1's intervals.
CONFIDENCE = 0.95
#: The models of Table 1 (those whose pedal stiffness changes with the road, sec. 4.4).
TABLE1_MODELS = (2, 3, 4)
#: key in a trial record -> (label, unit, factor from SI to the unit shown)
QUANTITIES = {
    "phase_plane_area_m2_s": ("area", "m²/s ×10⁻³", 1e3),
    "peak_stroke_m": ("peak depression", "mm", 1e3),
    "peak_stroke_rate_m_s": ("peak depression speed", "m/s", 1.0),
}


def mean_ci(values: Sequence[float], level: float = CONFIDENCE) -> tuple[float, float]:
    """Mean and the half-width of its Student-t confidence interval (nan for fewer than 2 values)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return math.nan, math.nan
    m = float(v.mean())
    if v.size < 2:
        return m, math.nan
    return m, float(stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))


def compare(dry: Sequence[float], wet: Sequence[float]) -> float:
    """The unpaired two-tailed Student t-test's p of dry against wet/icy (nan if either has < 2)."""
    if len(dry) < 2 or len(wet) < 2:
        return math.nan
    return float(stats.ttest_ind(np.asarray(dry, float), np.asarray(wet, float)).pvalue)


def p_from_summary(
    dry_mean: float, dry_ci: float, dry_n: int, wet_mean: float, wet_ci: float, wet_n: int, level: float = CONFIDENCE
) -> float:
    """:func:`compare`'s p from what a table prints instead of the samples: each group's mean, the
    half-width of its Student-t confidence interval (:func:`mean_ci`) and n.  The SD is recovered
    from the half-width, ``ci = t_{(1+level)/2, n-1} sd / sqrt(n)``; nan if either n < 2."""
    if dry_n < 2 or wet_n < 2:
        return math.nan

    def sd(ci: float, n: int) -> float:
        return ci * math.sqrt(n) / float(stats.t.ppf(0.5 + level / 2, n - 1))

    return float(
        stats.ttest_ind_from_stats(
            dry_mean, sd(dry_ci, dry_n), dry_n, wet_mean, sd(wet_ci, wet_n), wet_n, equal_var=True
        ).pvalue
    )


@dataclass(frozen=True)
class Cell:
    group: str
    model: int
    quantity: str
    dry_mean: float
    dry_ci: float
    dry_n: int
    wet_mean: float
    wet_ci: float
    wet_n: int
    p: float


def table1(records: Iterable[dict], group_of=lambda r: "all", models: Sequence[int] = TABLE1_MODELS) -> list[Cell]:
    """Table 1's cells for every group (``group_of(record)``, e.g. the subject) and model; values
    in the units of :data:`QUANTITIES`."""
    recs = list(records)
    cells = []
    for group in sorted({group_of(r) for r in recs}):
        mine = [r for r in recs if group_of(r) == group]
        for model in models:
            for key, (label, _unit, factor) in QUANTITIES.items():
                dry = [float(r[key]) * factor for r in mine if int(r["model"]) == model and r["road"] == "dry"]
                wet = [float(r[key]) * factor for r in mine if int(r["model"]) == model and r["road"] == "wet"]
                (md, cd), (mw, cw) = mean_ci(dry), mean_ci(wet)
                cells.append(Cell(group, model, label, md, cd, len(dry), mw, cw, len(wet), compare(dry, wet)))
    return cells


def markdown(cells: Sequence[Cell], paper: dict | None = None) -> str:
    """The cells as a Markdown table; with ``paper`` (model -> label -> (dry, ci, wet, ci, p)) the
    paper's values beside ours."""
    head = "| group | model | quantity | dry | wet/icy | p |"
    rule = "|---|---|---|---|---|---|"
    if paper:
        head += " dry (paper) | wet/icy (paper) | p (paper) |"
        rule += "---|---|---|"
    lines = [head, rule]
    units = {label: unit for label, unit, _f in QUANTITIES.values()}
    for c in cells:
        line = (
            f"| {c.group} | {c.model} | {c.quantity} ({units[c.quantity]}) | {_fmt(c.dry_mean, c.dry_ci, c.dry_n)} | "
            f"{_fmt(c.wet_mean, c.wet_ci, c.wet_n)} | {c.p:.2g} |"
        )
        if paper:
            pd_, pcd, pw, pcw, pp = paper[c.model][c.quantity]
            line += f" {pd_} ± {pcd} | {pw} ± {pcw} | {pp:.2g} |"
        lines.append(line)
    return "\n".join(lines)


def _fmt(mean: float, ci: float, n: int) -> str:
    if n == 0:
        return "–"
    return f"{mean:.3g} ± {ci:.2g} (n={n})" if math.isfinite(ci) else f"{mean:.3g} (n={n})"


CSV_COLUMNS = ("group", "model", "quantity", "dry_mean", "dry_ci95", "dry_n", "wet_mean", "wet_ci95", "wet_n", "p")


def csv_rows(cells: Sequence[Cell]) -> list[list]:
    return [
        [c.group, c.model, c.quantity, c.dry_mean, c.dry_ci, c.dry_n, c.wet_mean, c.wet_ci, c.wet_n, c.p] for c in cells
    ]


#: Table 1 of the paper (Park 2005; normalised units it does not state): model -> quantity -> (dry mean, dry CI,
#: wet mean, wet CI, p)
PAPER_TABLE1 = {
    2: {
        "area": (3.430, 0.862, 3.123, 0.589, 0.5332),
        "peak depression": (0.984, 0.071, 1.002, 0.089, 0.7376),
        "peak depression speed": (5.392, 1.170, 5.259, 0.988, 0.8702),
    },
    3: {
        "area": (3.849, 0.463, 3.591, 0.320, 0.3418),
        "peak depression": (1.142, 0.055, 1.203, 0.015, 0.03123),
        "peak depression speed": (3.085, 0.504, 4.316, 0.269, 0.00006111),
    },
    4: {
        "area": (4.135, 0.759, 6.072, 0.877, 0.001208),
        "peak depression": (1.103, 0.068, 1.189, 0.020, 0.00004163),
        "peak depression speed": (6.588, 1.241, 7.570, 1.095, 0.2211),
    },
}
