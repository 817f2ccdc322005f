"""A virtual study against the paper: each effect's direction and significance, ours beside Park (2005)'s.

What the paper found is data here, each finding with its source (:data:`PAPER_TABLE1`,
:data:`PAPER_CLAIMS`); nothing in the simulator is tuned to it.  Three kinds of effect:

* **Table 1, dry against wet/icy** (Models 2, 3 and 4; area, peak depression, peak
  depression speed): the direction of the wet/icy mean against the dry one and whether the
  unpaired two-tailed Student t-test gives p < 0.05, ours (the pooled cells of
  :func:`bbw_sim.analysis.table1.table1`) against the paper's printed means and p.  The
  paper's values are in units it normalised without saying how, ours in SI: only directions
  and significance are compared, never values.
* **Models 3 and 4 against Model 2** in road-condition awareness (Fig. 13) and situation
  adaptation (Fig. 14): each driver's mean score per trial, Model 3 (4) minus Model 2, over
  the drivers (paired Student t-test).  The paper says "higher" and reports no test.
* **The rankings of Figs. 13 and 14** in the paper's words (for each driver Models 3 and 4
  above the others; Model 4 read correctly in most situations; Models 3 and 4 rated high
  with small variation among drivers; Model 1 the largest variation).

Scores are compared per trial (each driver's mean over its trials of a model), not as the
figures' sums: a protocol that runs some models in more experiments (park2005 runs Models
2-4 in the phase-plane experiment too) would otherwise rank them higher for that alone.

Verdicts: ``agrees`` (same significance and, where significant, same direction),
``same direction, p >= 0.05`` (the paper states a direction, ours has it without
significance), ``differs``, ``n/a`` (too few trials or drivers to say).
"""

from __future__ import annotations

import csv
import html
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from . import table1
from .table1 import QUANTITIES, TABLE1_MODELS, Cell

#: The paper's significance level: "Statistically significant changes (p<0.05, Student's t-test)
#: depending on road conditions are marked by bold face" (sec. 4.4).
ALPHA = 0.05
#: The group of the pooled Table 1 cells (bbw_sim.analysis.table1.table1's default group).
POOLED = "all"
AGREES, SAME_DIRECTION, DIFFERS, NA = "agrees", "same direction, p >= 0.05", "differs", "n/a"
UP, DOWN, NONE = "higher", "lower", "no change"
TABLE1_SOURCE = "Park (2005), Table 1 and sec. 4.4"
#: Table 1 as printed (normalised units the paper does not state): (model, quantity) -> (dry mean,
#: dry 95 % CI, wet/icy mean, wet/icy 95 % CI, p of the unpaired two-tailed Student t-test).
PAPER_TABLE1: dict[tuple[int, str], tuple[float, float, float, float, float]] = {
    (model, quantity): cell for model, cells in table1.PAPER_TABLE1.items() for quantity, cell in cells.items()
}
#: summary.csv columns of the two scores (sec. 4.3)
AWARENESS, ADAPTATION = "road_score", "adaptation_score"
SCORE_NAMES = {AWARENESS: "road-condition awareness (Fig. 13)", ADAPTATION: "situation adaptation (Fig. 14)"}
ALL_MODELS = (1, 2, 3, 4, 5)
PROPOSED = (3, 4)  # the two new designs (sec. 3)
CONVENTIONAL = (1, 2, 5)
BASELINE = 2  # the conventional ABS with pedal vibration, against which Models 3 and 4 are read


@dataclass(frozen=True)
class Claim:
    """One statement of the paper about Fig. 13 or 14, and how it is checked (``kind``)."""

    name: str
    kind: str  # "each_driver_above", "mostly_correct", "population_above", "spread_below", "largest_spread"
    score: str  # AWARENESS or ADAPTATION
    models: tuple[int, ...]  # the models the statement is about
    others: tuple[int, ...]  # the models they are compared with
    quote: str
    source: str


PAPER_CLAIMS: tuple[Claim, ...] = (
    Claim(
        "awareness: Models 3 and 4 above Models 1, 2 and 5, for each driver",
        "each_driver_above",
        AWARENESS,
        PROPOSED,
        CONVENTIONAL,
        "for each driver the ratings were considerably higher for Models 3 and 4",
        "Park (2005), sec. 4.4, Fig. 13",
    ),
    Claim(
        "awareness: Model 4 read correctly in most situations",
        "mostly_correct",
        AWARENESS,
        (4,),
        (),
        "Especially in Model 4, the drivers recognized the road conditions correctly in most situations",
        "Park (2005), sec. 4.4, Fig. 13",
    ),
    Claim(
        "adaptation: Models 3 and 4 rated highest",
        "population_above",
        ADAPTATION,
        PROPOSED,
        CONVENTIONAL,
        "Model 3 and Model 4 had high ratings",
        "Park (2005), sec. 4.4, Fig. 14",
    ),
    Claim(
        "adaptation: Models 3 and 4 vary less among drivers than Model 1",
        "spread_below",
        ADAPTATION,
        PROPOSED,
        (1,),
        "Model 3 and Model 4 had high ratings with small variations among the drivers",
        "Park (2005), sec. 4.4, Fig. 14",
    ),
    Claim(
        "adaptation: Model 1 varies most among drivers",
        "largest_spread",
        ADAPTATION,
        (1,),
        (2, 3, 4, 5),
        "Model 1 showed the largest variation among drivers",
        "Park (2005), sec. 4.4, Fig. 14",
    ),
)
#: The paper's statement that Models 3 and 4 score above Model 2 (no test reported), per score.
AGAINST_BASELINE_SOURCE = {
    AWARENESS: (
        "It is evident from the ratings that the drivers perceived road conditions easily in Models 3 and 4",
        "Park (2005), sec. 4.4, Fig. 13",
    ),
    ADAPTATION: (
        "the proposed designs appeared to help the driver's situation adaptability",
        "Park (2005), sec. 4.4, Fig. 14",
    ),
}


@dataclass(frozen=True)
class Effect:
    """One effect: the paper's finding and ours, and whether they agree."""

    section: str  # "Table 1", "against Model 2", "Figs. 13-14"
    name: str
    paper: str
    ours: str
    verdict: str
    source: str
    quote: str = ""  # the paper's words, where the finding is a statement rather than a number


def _direction(diff: float) -> str:
    return NONE if diff == 0 or not math.isfinite(diff) else UP if diff > 0 else DOWN


def _p(p: float) -> str:
    return "p = n/a" if not math.isfinite(p) else f"p = {p:.2g}"


def table1_effects(cells: Iterable[Cell]) -> list[Effect]:
    """Each pooled Table 1 cell of Models 2-4: wet/icy against dry, direction and significance."""
    units = {label: unit for label, unit, _f in QUANTITIES.values()}
    pooled = {(c.model, c.quantity): c for c in cells if c.group == POOLED}
    out: list[Effect] = []
    for model in TABLE1_MODELS:
        for _key, (label, _unit, _f) in QUANTITIES.items():
            dry, _dci, wet, _wci, p_paper = PAPER_TABLE1[(model, label)]
            sig_paper = p_paper < ALPHA
            dir_paper = _direction(wet - dry)
            paper = f"wet/icy {dir_paper}, {_p(p_paper)}" + (" (significant)" if sig_paper else "")
            c = pooled.get((model, label))
            name = f"Model {model} {label}, wet/icy against dry"
            if c is None or not (math.isfinite(c.p) and math.isfinite(c.dry_mean) and math.isfinite(c.wet_mean)):
                out.append(Effect("Table 1", name, paper, "too few emergency trials", NA, TABLE1_SOURCE))
                continue
            sig = c.p < ALPHA
            ours_dir = _direction(c.wet_mean - c.dry_mean)
            ours = f"wet/icy {ours_dir} ({c.dry_mean:.3g} -> {c.wet_mean:.3g} {units[label]}), {_p(c.p)}" + (
                " (significant)" if sig else ""
            )
            if sig != sig_paper:
                verdict = DIFFERS
            elif sig and ours_dir != dir_paper:
                verdict = DIFFERS
            else:
                verdict = AGREES
            out.append(Effect("Table 1", name, paper, ours, verdict, TABLE1_SOURCE))
    return out


def per_driver_means(trials: Iterable[dict[str, Any]], score: str) -> dict[str, dict[int, float]]:
    """subject -> model -> the mean of ``score`` over that subject's trials of that model (unscored left out)."""
    acc: dict[str, dict[int, list[float]]] = {}
    for t in trials:
        v = t.get(score)
        if v is None or not math.isfinite(float(v)):
            continue
        acc.setdefault(str(t["subject"]), {}).setdefault(int(t["model"]), []).append(float(v))
    return {s: {m: float(np.mean(v)) for m, v in ms.items()} for s, ms in acc.items()}


def _complete(means: dict[str, dict[int, float]], models: Sequence[int]) -> dict[str, dict[int, float]]:
    """The drivers that have a mean for every one of ``models``."""
    return {s: ms for s, ms in means.items() if all(m in ms for m in models)}


def against_baseline(trials: Sequence[dict[str, Any]]) -> list[Effect]:
    """Models 3 and 4 against Model 2, per score: the mean over drivers of the per-driver difference, paired t."""
    out: list[Effect] = []
    for score, label in SCORE_NAMES.items():
        quote, source = AGAINST_BASELINE_SOURCE[score]
        means = per_driver_means(trials, score)
        for model in PROPOSED:
            name = f"{label}: Model {model} against Model {BASELINE}"
            paper = f"Model {model} {UP} (no test reported)"
            both = _complete(means, (model, BASELINE))
            d = np.array([ms[model] - ms[BASELINE] for ms in both.values()])
            if d.size < 2:
                out.append(
                    Effect("against Model 2", name, paper, f"{d.size} driver(s) with both models", NA, source, quote)
                )
                continue
            p = (
                float(
                    stats.ttest_rel([ms[model] for ms in both.values()], [ms[BASELINE] for ms in both.values()]).pvalue
                )
                if np.any(d != 0)
                else 1.0
            )
            mean = float(d.mean())
            ours = f"Model {model} {_direction(mean)} by {mean:+.2f} points per trial (n = {d.size} drivers), {_p(p)}"
            verdict = DIFFERS if _direction(mean) != UP else AGREES if p < ALPHA else SAME_DIRECTION
            out.append(Effect("against Model 2", name, paper, ours, verdict, source, quote))
    return out


def _fmt_models(ms: dict[int, float]) -> str:
    return ", ".join(f"M{m} {v:.2f}" for m, v in sorted(ms.items()))


def claim_effect(claim: Claim, trials: Sequence[dict[str, Any]]) -> Effect:
    """One statement about Fig. 13 or 14, checked on the study's trials."""
    paper = "stated (no test reported)"
    means = per_driver_means(trials, claim.score)

    def effect(ours: str, verdict: str) -> Effect:
        return Effect("Figs. 13-14", claim.name, paper, ours, verdict, claim.source, claim.quote)

    if claim.kind == "mostly_correct":
        (model,) = claim.models
        scores = [float(t[claim.score]) for t in trials if int(t["model"]) == model and t.get(claim.score) is not None]
        if not scores:
            return effect(f"no rated trial of Model {model}", NA)
        correct = sum(1 for s in scores if s > 0) / len(scores)
        return effect(f"correct in {correct:.0%} of {len(scores)} trials", AGREES if correct > 0.5 else DIFFERS)
    models = tuple(claim.models) + tuple(claim.others)
    full = _complete(means, models)
    if not full:
        return effect("no driver ran all of " + ", ".join(f"Model {m}" for m in models), NA)
    pop = {m: float(np.mean([ms[m] for ms in full.values()])) for m in models}
    if claim.kind == "each_driver_above":
        above = sum(1 for ms in full.values() if min(ms[m] for m in claim.models) > max(ms[m] for m in claim.others))
        share = above / len(full)
        return effect(
            f"for {above} of {len(full)} drivers; mean per trial {_fmt_models(pop)}", AGREES if share > 0.5 else DIFFERS
        )
    if claim.kind == "population_above":
        ok = min(pop[m] for m in claim.models) > max(pop[m] for m in claim.others)
        return effect(f"mean per trial {_fmt_models(pop)}", AGREES if ok else DIFFERS)
    if len(full) < 2:
        return effect(f"{len(full)} driver: no spread among drivers", NA)
    sd = {m: float(np.std([ms[m] for ms in full.values()], ddof=1)) for m in models}
    ours = f"SD among {len(full)} drivers {_fmt_models(sd)}"
    if claim.kind == "spread_below":
        ok = max(sd[m] for m in claim.models) < min(sd[m] for m in claim.others)
    elif claim.kind == "largest_spread":
        ok = min(sd[m] for m in claim.models) > max(sd[m] for m in claim.others)
    else:
        raise ValueError(f"unknown claim kind {claim.kind!r}")
    return effect(ours, AGREES if ok else DIFFERS)


def compare_with_paper(trials: Sequence[dict[str, Any]], cells: Iterable[Cell]) -> list[Effect]:
    """Every effect: Table 1's cells, Models 3 and 4 against Model 2, and the claims about Figs. 13-14.
    ``trials``: the experiment trials of the sessions (:class:`bbw_sim.analysis.sessions.Analysed`'s)."""
    return table1_effects(cells) + against_baseline(trials) + [claim_effect(c, trials) for c in PAPER_CLAIMS]


COMPARISON_CSV = "comparison.csv"
COMPARISON_MD = "comparison.md"
REPORT_HTML = "report.html"
REPORT_ANCHOR = "<h2>Sessions</h2>"  # bbw_sim.analysis.sessions' report: the comparison goes before this heading


def tally(effects: Sequence[Effect]) -> str:
    """'7 agree, 2 same direction only, 3 differ, 1 n/a'."""
    n = {v: sum(1 for e in effects if e.verdict == v) for v in (AGREES, SAME_DIRECTION, DIFFERS, NA)}
    return (
        f"{n[AGREES]} agree, {n[SAME_DIRECTION]} same direction only (p >= {ALPHA}), {n[DIFFERS]} differ, {n[NA]} n/a"
    )


def markdown(effects: Sequence[Effect], drivers: int) -> str:
    lines = [
        f"# The study against the paper ({drivers} simulated drivers)",
        "",
        f"Verdicts: {tally(effects)}.  Significance at p < {ALPHA} (the paper's bold face); Table 1's values "
        f"are compared by direction and significance only (the paper's are normalised, ours in SI units).  "
        f"Scores are each driver's mean per trial.  The paper's findings are data "
        f"(bbw_sim/analysis/study.py), nothing is tuned to them.",
        "",
        "| | effect | paper | ours | verdict |",
        "|---|---|---|---|---|",
    ]
    for e in effects:
        said = f' "{e.quote}"' if e.quote else ""
        lines.append(f"| {e.section} | {e.name} | {e.paper}{said} ({e.source}) | {e.ours} | {e.verdict} |")
    return "\n".join(lines) + "\n"


def report_section(effects: Sequence[Effect], drivers: int) -> str:
    esc = html.escape
    rows = "".join(
        f"<tr><td>{esc(e.section)}</td><td>{esc(e.name)}</td><td>{esc(e.paper)}<br><small>"
        f"{esc(chr(34) + e.quote + chr(34) + ' ') if e.quote else ''}{esc(e.source)}</small></td><td>{esc(e.ours)}</td><td>{esc(e.verdict)}</td></tr>"
        for e in effects
    )
    return (
        f"<h2>Against the paper ({drivers} simulated drivers)</h2>\n<p>{esc(tally(effects))}. Significance at "
        f"p &lt; {ALPHA}; Table 1 by direction and significance only (the paper's values are normalised, ours in "
        f"SI units); scores as each driver's mean per trial.</p>\n<table><tr><th></th><th>effect</th><th>paper"
        f"</th><th>ours</th><th>verdict</th></tr>{rows}</table>\n"
    )


def write_comparison(effects: Sequence[Effect], out: str | Path, drivers: int) -> list[Path]:
    """comparison.csv and comparison.md in ``out``, and the section in its report.html (before the sessions)."""
    out = Path(out)
    with open(out / COMPARISON_CSV, "x", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(("section", "effect", "paper", "quote", "source", "ours", "verdict"))
        w.writerows((e.section, e.name, e.paper, e.quote, e.source, e.ours, e.verdict) for e in effects)
    (out / COMPARISON_MD).write_text(markdown(effects, drivers), encoding="utf-8")
    written = [out / COMPARISON_CSV, out / COMPARISON_MD]
    report = out / REPORT_HTML
    if report.is_file():
        text = report.read_text(encoding="utf-8")
        section = report_section(effects, drivers)
        at = text.find(REPORT_ANCHOR)
        at = at if at >= 0 else text.rfind("</body>")
        report.write_text(text[:at] + section + text[at:] if at >= 0 else text + section, encoding="utf-8")
        written.append(report)
    return written
