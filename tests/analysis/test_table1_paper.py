"""The paper's Table 1 checked against itself: do its printed means, 95 % CIs and n give
its printed p-values?

Sec. 4.4: "The mean values and the associated 95 % confidence intervals of the means (using
Student's t-distribution) ... Unless otherwise noted in the table, four independent plots were
estimated for each driver on each road condition" (four drivers: n = 16 per road) ... "Using an
unpaired, two-tailed Student's t-test".  So each group's SD is recovered from its CI half-width,
``half = t_{0.975, n-1} sd / sqrt(n)``, and p is Student's (equal variances) from the two means,
SDs and n: ``scipy.stats.ttest_ind_from_stats(..., equal_var=True)``, which the project's
:func:`bbw_sim.analysis.table1.p_from_summary` must equal (and, on samples with those statistics,
:func:`~bbw_sim.analysis.table1.compare` and :func:`~bbw_sim.analysis.table1.mean_ci`).

**The tolerance rule.**  The means and CIs are printed to 3 decimals, so each stands for any value
within half a unit of its last digit (± 0.0005); p is printed to 4 significant digits, so it
stands for ± half a unit of its 4th digit.  Over the box of the four rounded inputs, p spans an
interval [p_min, p_max] (its ends are at the box's corners: |t| grows with |Δmean| and falls with
either SD); a cell is *consistent* when that interval meets the printed p's rounding interval.

Result: at n = 16 two of the nine cells are consistent; six are consistent if a group had a plot
or more fewer or more than 16 (the table's own notes on n, which the text refers to, are not in
the seed text), one of them only with a very unequal n; and one cell (Model 4, peak depression)
contradicts itself for every n.  The significance at p < 0.05 (the paper's bold face) is the same
from the printed means and CIs in all nine cells.  The lists below say so cell by cell, with the
reason; /tmp/readme_table1.md (written by ``python tests/analysis/test_table1_paper.py``) as a table.
"""

from __future__ import annotations

import itertools
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: conftest
from conftest import REPO_ROOT, _skip_or_fail  # noqa: E402

from bbw_sim.analysis.table1 import compare, mean_ci, p_from_summary  # noqa: E402

SEED_TEXT = REPO_ROOT.parent / "shared" / "seed" / "000_ddef34382b8e7a22.txt"
EXCERPT = REPO_ROOT / "tests" / "data" / "park2005_table1.txt"  # Table 1 and its quoted p values, verbatim
N_PER_ROAD = 16  # four drivers x four plots, "unless otherwise noted in the table"
INPUT_HALF_UNIT = 0.0005  # means and CIs are printed to 3 decimals
P_DIGITS = 4  # p is printed to 4 significant digits
LEVEL = 0.95
AREA, DEPTH, SPEED = "area", "peak depression", "peak depression speed"

#: Table 1 as printed: (model, quantity) -> (dry mean, dry CI, wet/icy mean, wet/icy CI, mean difference, p)
TABLE1 = {
    (2, AREA): (3.430, 0.862, 3.123, 0.589, 0.307, 0.5332),
    (2, DEPTH): (0.984, 0.071, 1.002, 0.089, 0.018, 0.7376),
    (2, SPEED): (5.392, 1.170, 5.259, 0.988, 0.133, 0.8702),
    (3, AREA): (3.849, 0.463, 3.591, 0.320, 0.258, 0.3418),
    (3, DEPTH): (1.142, 0.055, 1.203, 0.015, 0.061, 0.03123),
    (3, SPEED): (3.085, 0.504, 4.316, 0.269, 1.231, 0.00006111),
    (4, AREA): (4.135, 0.759, 6.072, 0.877, 1.937, 0.001208),
    (4, DEPTH): (1.103, 0.068, 1.189, 0.020, 0.086, 0.00004163),
    (4, SPEED): (6.588, 1.241, 7.570, 1.095, 0.982, 0.2211),
}

#: Consistent at n = 16 per road, as the text says.
CONSISTENT = {(2, DEPTH), (3, DEPTH)}

#: Inconsistent at n = 16, consistent with another n: (n_dry, n_wet), the pair nearest to (16, 16)
#: (fewest plots added or dropped) that passes the rule, and why the cell disagrees at 16.
OTHER_N = {
    (2, AREA): ((16, 17), "p from the table at n=16 is 0.5340-0.5371, printed 0.5332; one more wet/icy plot fits"),
    (2, SPEED): (
        (16, 9),
        "p at n=16 is 0.8532-0.8555, printed 0.8702; only a much smaller wet/icy group "
        "(9 plots, or 20 against 12) fits: a very different n, or a slip in a CI",
    ),
    (3, AREA): ((16, 15), "p at n=16 is 0.3339-0.3388, printed 0.3418; one wet/icy plot fewer fits"),
    (3, SPEED): ((14, 15), "p at n=16 is 7.15e-5-7.53e-5, printed 6.111e-5; 14 and 15 plots (or 20 and 20) fit"),
    (4, AREA): ((16, 15), "p at n=16 is 0.001247-0.001273, printed 0.001208; one wet/icy plot fewer fits"),
    (4, SPEED): ((17, 15), "p at n=16 is 0.2151-0.2164, printed 0.2211; 17 and 15 plots fit"),
}
#: A pair within this many plots of 16 per group is "a plot or two lost or added"; beyond it, a very different n.
NEAR_PLOTS = 3

#: Inconsistent for every n: the numbers contradict each other.
CONTRADICTORY = {
    (4, DEPTH): "p from the table is 0.013-0.017 at n=16 (and above 0.004 for any n up to 60), printed 4.163e-5 "
    "(in the text too): 300 times smaller at n=16.  The dry CI 0.068 would have to be about 0.033 for the "
    "printed p at n=16; still significant at p<0.05 either way",
}
SEARCH_N = range(2, 61)  # the n tried for CONTRADICTORY
OTHER_N_RANGE = range(8, 25)  # 2 to 6 plots per driver: where OTHER_N's nearest pairs are looked for


# ------------------------------------------------------------------ the rule
def sd_from_ci(ci: float, n: int) -> float:
    return ci * math.sqrt(n) / float(stats.t.ppf(0.5 + LEVEL / 2, n - 1))


def p_scipy(dm: float, dc: float, wm: float, wc: float, n_dry: int, n_wet: int) -> float:
    return float(
        stats.ttest_ind_from_stats(
            dm, sd_from_ci(dc, n_dry), n_dry, wm, sd_from_ci(wc, n_wet), n_wet, equal_var=True
        ).pvalue
    )


def p_interval(cell: tuple, n_dry: int = N_PER_ROAD, n_wet: int = N_PER_ROAD) -> tuple[float, float]:
    """[p_min, p_max] over the rounding box of the printed means and CIs."""
    dm, dc, wm, wc = cell[:4]
    h = INPUT_HALF_UNIT
    ps = [p_scipy(dm + a, dc + b, wm + c, wc + d, n_dry, n_wet) for a, b, c, d in itertools.product((-h, h), repeat=4)]
    return min(ps), max(ps)


def p_interval_grid(cell: tuple, ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`p_interval` for every (n_dry, n_wet) in ns x ns at once (Student's t written out, as
    ttest_ind_from_stats computes it): arrays [i, j] for n_dry = ns[i], n_wet = ns[j]."""
    dm, dc, wm, wc = cell[:4]
    h = INPUT_HALF_UNIT
    corners = np.array(list(itertools.product((-h, h), repeat=4)))  # (16, 4)
    n1, n2 = ns[:, None, None].astype(float), ns[None, :, None].astype(float)
    q = lambda n: stats.t.ppf(0.5 + LEVEL / 2, n - 1)  # noqa: E731
    s1 = (dc + corners[:, 1]) * np.sqrt(n1) / q(n1)
    s2 = (wc + corners[:, 3]) * np.sqrt(n2) / q(n2)
    df = n1 + n2 - 2
    sp2 = ((n1 - 1) * s1**2 + (n2 - 1) * s2**2) / df
    t = ((dm + corners[:, 0]) - (wm + corners[:, 2])) / np.sqrt(sp2 * (1 / n1 + 1 / n2))
    p = 2 * stats.t.sf(np.abs(t), df)
    return p.min(axis=2), p.max(axis=2)


def printed_interval(p: float) -> tuple[float, float]:
    half = 0.5 * 10.0 ** (math.floor(math.log10(p)) - (P_DIGITS - 1))
    return p - half, p + half


def consistent(cell: tuple, n_dry: int = N_PER_ROAD, n_wet: int = N_PER_ROAD) -> bool:
    lo, hi = p_interval(cell, n_dry, n_wet)
    plo, phi = printed_interval(cell[5])
    return lo <= phi and hi >= plo


# ------------------------------------------------------------------ the transcription
def _excerpt() -> tuple[str, str]:
    """(Table 1, the quoted p values) of the excerpt."""
    excerpt = EXCERPT.read_text(encoding="utf-8")
    table = excerpt[excerpt.index("=== table\n") + len("=== table\n") : excerpt.index("=== quotes\n")]
    return table, excerpt[excerpt.index("=== quotes\n") :]


def test_the_excerpt_is_the_papers_text_verbatim():
    """The excerpt's Table 1 and quoted p values are in the paper's text as they stand.  The seed
    lies beside the repository, here and in CI; under CI=true a missing seed fails this check,
    elsewhere it skips, saying where it looked."""
    if not SEED_TEXT.is_file():
        _skip_or_fail(f"the paper's text is not at {SEED_TEXT}: cannot check the excerpt against it")
    text = SEED_TEXT.read_text(encoding="utf-8")
    table, quotes = _excerpt()
    assert table.rstrip() in text
    for q in quotes.splitlines()[1:]:
        assert q in text.replace("p= ", "p="), q


def test_the_cells_are_transcribed_from_the_paper_as_the_project_quotes_them():
    from bbw_sim.analysis.table1 import PAPER_TABLE1

    assert {(m, q): v for m, cells in PAPER_TABLE1.items() for q, v in cells.items()} == {
        k: (v[0], v[1], v[2], v[3], v[5]) for k, v in TABLE1.items()
    }
    table, quotes = _excerpt()
    rows = re.findall(
        r"Model (\d)\s+((?:[\d.]+±[\d.]+\s+){6})\s*Mean difference.*?\n\s*((?:[\d.]+\s+){5}[\d.]+)", table, re.S
    )
    assert len(rows) == 3
    for model, stats_text, diffs_text in rows:
        pairs = [tuple(map(float, s.split("±"))) for s in stats_text.split()]
        diffs = list(map(float, diffs_text.split()))
        for i, q in enumerate((AREA, DEPTH, SPEED)):
            (dm, dc), (wm, wc) = pairs[2 * i], pairs[2 * i + 1]
            assert TABLE1[int(model), q] == (dm, dc, wm, wc, diffs[2 * i], diffs[2 * i + 1])
    for p in ("0.03123", "0.00006111", "0.001208", "0.00004163"):  # the p-values the text quotes again
        assert f"p={p}" in quotes


def test_the_printed_mean_differences_are_the_differences_of_the_printed_means():
    for key, (dm, _dc, wm, _wc, diff, _p) in TABLE1.items():
        assert round(abs(wm - dm), 3) == diff, key


# ------------------------------------------------------------------ the project's function is scipy's
@pytest.mark.parametrize("key", sorted(TABLE1))
def test_p_from_summary_is_scipys_student_t_and_the_raw_sample_path(key):
    dm, dc, wm, wc, _diff, _p = TABLE1[key]
    n = N_PER_ROAD
    want = p_scipy(dm, dc, wm, wc, n, n)
    assert p_from_summary(dm, dc, n, wm, wc, n) == pytest.approx(want, rel=1e-12)
    # samples with exactly these means and SDs: table1's own path from raw samples gives the same
    z = np.random.default_rng(11).standard_normal((2, n))
    z = (z - z.mean(axis=1, keepdims=True)) / z.std(axis=1, ddof=1, keepdims=True)
    dry, wet = dm + sd_from_ci(dc, n) * z[0], wm + sd_from_ci(wc, n) * z[1]
    assert mean_ci(dry) == pytest.approx((dm, dc), rel=1e-12)
    assert mean_ci(wet) == pytest.approx((wm, wc), rel=1e-12)
    assert compare(dry, wet) == pytest.approx(want, rel=1e-9)


# ------------------------------------------------------------------ the paper against itself
def test_every_cell_is_classified_once():
    groups = [CONSISTENT, set(OTHER_N), set(CONTRADICTORY)]
    assert set().union(*groups) == set(TABLE1)
    assert sum(map(len, groups)) == len(TABLE1)


@pytest.mark.parametrize("key", sorted(CONSISTENT))
def test_the_consistent_cells_give_the_printed_p_at_n_16(key):
    assert consistent(TABLE1[key]), (key, p_interval(TABLE1[key]), TABLE1[key][5])


@pytest.mark.parametrize("key", sorted(set(OTHER_N) | set(CONTRADICTORY)))
def test_the_documented_cells_do_disagree_at_n_16(key):
    """Listed as disagreeing: they fail the rule (were one to pass, it would have to move up)."""
    assert not consistent(TABLE1[key]), (key, p_interval(TABLE1[key]), TABLE1[key][5])


@pytest.mark.parametrize("key", sorted(OTHER_N))
def test_the_other_n_cells_fit_their_nearest_n_and_none_nearer(key):
    (n_dry, n_wet), _why = OTHER_N[key]
    cell = TABLE1[key]
    assert consistent(cell, n_dry, n_wet)
    dist = abs(n_dry - N_PER_ROAD) + abs(n_wet - N_PER_ROAD)
    nearer = [
        (a, b)
        for a in OTHER_N_RANGE
        for b in OTHER_N_RANGE
        if abs(a - N_PER_ROAD) + abs(b - N_PER_ROAD) < dist and consistent(cell, a, b)
    ]
    assert nearer == []
    near = max(abs(n_dry - N_PER_ROAD), abs(n_wet - N_PER_ROAD)) <= NEAR_PLOTS
    assert near == (key != (2, SPEED))  # all but Model 2's speed: within a plot or three of 16


@pytest.mark.parametrize("key", sorted(CONTRADICTORY))
def test_the_contradictory_cell_fits_no_n(key):
    cell = TABLE1[key]
    ns = np.array(SEARCH_N)
    lo, hi = p_interval_grid(cell, ns)
    k = list(SEARCH_N).index(N_PER_ROAD)
    assert (lo[k, k], hi[k, k]) == pytest.approx(p_interval(cell), rel=1e-9)  # the grid is the rule
    plo, phi = printed_interval(cell[5])
    assert not ((lo <= phi) & (hi >= plo)).any()  # no (n_dry, n_wet) up to 60 gives the printed p
    assert lo.diagonal().min() > 90 * cell[5]


@pytest.mark.parametrize("key", sorted(TABLE1))
def test_the_significance_the_paper_marks_follows_from_its_means_and_cis(key):
    lo, hi = p_interval(TABLE1[key])
    printed_significant = TABLE1[key][5] < 0.05
    assert (hi < 0.05) if printed_significant else (lo > 0.05)


def test_the_rule_fails_a_deliberately_wrong_cell():
    good = TABLE1[3, DEPTH]
    assert consistent(good)
    wrong_p = good[:5] + (0.04123,)  # a digit of p changed
    wrong_mean = (good[0], good[1], 1.223, good[3], good[4], good[5])  # a wet mean 0.02 off
    assert not consistent(wrong_p)
    assert not consistent(wrong_mean)
    assert not consistent(good, 4, 4)  # n = 4 (one driver's plots) instead of 16


# ------------------------------------------------------------------ the note
def note() -> str:
    lines = [
        "# Table 1 of the paper against itself",
        "",
        "p from the printed means, 95 % CIs (Student t) and n = 16 per road (4 drivers x 4 plots), unpaired "
        "two-tailed Student t-test (`scipy.stats.ttest_ind_from_stats`, equal variances; "
        "`bbw_sim.analysis.table1.p_from_summary`).  The interval is p over the rounding of the printed "
        "inputs (each ± 0.0005); a cell is consistent when it meets the printed p's rounding "
        "(± half a unit of its 4th significant digit).  Checked by `tests/analysis/test_table1_paper.py`.",
        "",
        "| cell | printed p | p from means/CIs, n = 16 | verdict |",
        "|---|---|---|---|",
    ]
    for key in sorted(TABLE1):
        lo, hi = p_interval(TABLE1[key])
        if key in CONSISTENT:
            verdict = "consistent"
        elif key in OTHER_N:
            (a, b), why = OTHER_N[key]
            verdict = f"disagrees at n=16; consistent with n = {a} dry, {b} wet/icy ({why})"
        else:
            verdict = f"contradictory: {CONTRADICTORY[key]}"
        lines.append(f"| Model {key[0]}, {key[1]} | {TABLE1[key][5]:.4g} | {lo:.4g} – {hi:.4g} | {verdict} |")
    lines += [
        "",
        "The printed mean differences are the differences of the printed means in every cell, and every "
        "cell's significance at p < 0.05 (the paper's bold face) follows from its means and CIs.",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    Path("/tmp/readme_table1.md").write_text(note(), encoding="utf-8")
    print(note())
