"""Sessions into Table 1, Figures 12-14 and report.html (bbw_sim/analysis/sessions.py)."""

from __future__ import annotations

import csv
import shutil
import sys
import textwrap

import numpy as np
import pytest
from scipy import stats

from bbw_sim.analysis.sessions import analyze
from bbw_sim.config import load_config
from bbw_sim.errors import UserError
from bbw_sim.session.runner import run_session

EMERGENCIES = textwrap.dedent("""\
    name: emergencies
    description: Table 1's trials only
    break_s: 0
    estimate: {rating_prompt_s: 4.0, trial_setup_s: 1.0}
    practice: {models: [2], situations: [gentle-dry], simulated_trials: 1, ask_road: false}
    experiments:
      - name: phase-plane
        models: [2, 3, 4]
        situations: [emergency-dry, emergency-wet]
        repeats: 2
        ask_road: true
        target_minutes: 1
""")


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    root = tmp_path_factory.mktemp("an")
    proto = root / "p.yaml"
    proto.write_text(EMERGENCIES)
    logs = root / "logs"
    for subject in ("1", "2"):
        assert (
            run_session(load_config(), subject=subject, protocol=str(proto), out=logs, seed=4, resume=False, quiet=True)
            == 0
        )
    return logs


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_table1_per_subject_and_pooled_matches_scipy(sessions, tmp_path):
    out, a = analyze([sessions], tmp_path / "analysis")
    assert a.problems == [] and len(a.sessions) == 2 and len(a.trials) == 24
    cells = _rows(out / "table1.csv")
    assert {c["group"] for c in cells} == {"sub-1", "sub-2", "all"}
    pooled = next(c for c in cells if c["group"] == "all" and c["model"] == "4" and c["quantity"] == "peak depression")
    summary = [
        r
        for s in ("1", "2")
        for r in _rows(sessions / f"sub-{s}" / "ses-01" / "summary.csv")
        if r["model"] == "4" and r["block"] != "practice"
    ]
    dry = [float(r["peak_stroke_m"]) * 1e3 for r in summary if r["road"] == "dry"]
    wet = [float(r["peak_stroke_m"]) * 1e3 for r in summary if r["road"] == "wet"]
    assert int(pooled["dry_n"]) == len(dry) == 4 and int(pooled["wet_n"]) == len(wet) == 4
    assert float(pooled["dry_mean"]) == pytest.approx(np.mean(dry))
    lo, hi = stats.t.interval(0.95, len(dry) - 1, loc=np.mean(dry), scale=stats.sem(dry))
    assert float(pooled["dry_ci95"]) == pytest.approx((hi - lo) / 2)
    assert float(pooled["p"]) == pytest.approx(stats.ttest_ind(dry, wet).pvalue)
    for name in ("fig12_phase_planes.png", "fig13_road_awareness.png", "fig14_situation_adaptation.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 3 and "sub-2" in page and "config SHA-256" in page


def test_a_corrupt_session_is_listed_and_the_others_analysed(sessions, tmp_path):
    logs = tmp_path / "logs"
    shutil.copytree(sessions, logs)
    bad = logs / "sub-2" / "ses-01" / "summary.csv"
    rows = list(csv.reader(bad.open(newline="")))
    rows[3][rows[0].index("peak_stroke_m")] = "12x"  # line 4 of the file: a value that is no number
    with bad.open("w", newline="") as f:
        csv.writer(f).writerows(rows)
    with bad.open("a") as f:
        f.write("1,phase-plane,1,2,emergency-dry,dr")  # and a last row cut short
    (
        logs
        / "sub-1"
        / "ses-01"
        / next(r["folder"] for r in _rows(logs / "sub-1" / "ses-01" / "summary.csv") if r["lead_event"] == "emergency")
        / "trial.csv"
    ).write_text("t_s,x\n1,")
    out, a = analyze([logs], tmp_path / "analysis")
    assert any("summary.csv line 4" in p and "not a number" in p for p in a.problems), a.problems
    assert any("cut short" in p for p in a.problems)
    assert any("trial.csv" in p for p in a.problems)
    assert len(a.trials) == 24 - 1  # the bad row left out, everything else analysed
    assert "summary.csv line 4" in (out / "report.html").read_text()


def test_an_analysis_never_overwrites(sessions, tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x").write_text("mine")
    with pytest.raises(UserError, match="not empty"):
        analyze([sessions], tmp_path / "a")
    with pytest.raises(UserError, match="no session"):
        analyze([tmp_path / "a"], tmp_path / "b")


def _no_child_left() -> bool:
    import os

    try:
        os.waitpid(-1, os.WNOHANG)
    except ChildProcessError:
        return True
    return False


def test_a_figure_drawn_beside_is_the_figure_drawn_here(monkeypatch):
    """Fig. 12 is drawn in a forked copy of the process (on Linux; elsewhere here, at once): the bytes
    that come back are those drawn in the process itself, and no copy is left behind."""
    import io
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bbw_sim.analysis import sessions as S

    monkeypatch.setattr(S, "_READERS", 2)  # a second core, as drawn_beside wants, on any machine
    fig, ax = plt.subplots()
    ax.plot(np.linspace(0, 1, 500), np.sin(np.linspace(0, 30, 500)))
    parent = os.getpid()
    pids: list[int] = []

    def draw() -> bytes:
        pids.append(os.getpid())  # (seen by the process that appends: here only when drawn here)
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        return buf.getvalue()

    here = draw()
    pids.clear()
    get = S.drawn_beside(draw)
    assert get() == here
    # on Linux not drawn in this process but in the copy; elsewhere drawn here (no fork)
    assert pids == ([] if sys.platform == "linux" else [parent])
    assert _no_child_left()
    plt.close(fig)
    assert parent == os.getpid()


def test_a_copy_that_fails_is_drawn_here_instead(monkeypatch):
    import os

    from bbw_sim.analysis import sessions as S

    monkeypatch.setattr(S, "_READERS", 2)
    parent = os.getpid()

    def draw() -> bytes:
        if os.getpid() != parent:
            raise RuntimeError("the copy fails")
        return b"drawn here"

    assert S.drawn_beside(draw)() == b"drawn here"
    assert _no_child_left()
