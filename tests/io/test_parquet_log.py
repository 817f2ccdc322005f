"""A trial's rows as trial.parquet (the study's logs): exact float64 columns with their units,
read by every reader the CSV is read by (replay --check, plot, export, fit, analyze), refused in one line
when corrupt, and scored from memory in a session as the disk holds them.
"""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from test_session import SMALL, SMALL_TRIALS, bbw

from bbw_sim.config import load_config
from bbw_sim.io.marker import check_complete, read_marker
from bbw_sim.io.triallog import read_rows, rows_file
from bbw_sim.timebase.simulated import run_logged_trial, run_trial
from bbw_sim.trial import COLUMNS, UNITS, TrialSpec

SPEC = TrialSpec(2, "emergency-wet", 3, 4)  # ABS cycling, the pedal pulsing: every column moves
NINE_DIGITS_REL = 5e-9  # what a 9-digit CSV print can differ from the float64 it printed (relative)


@pytest.fixture(scope="module")
def both(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("parquet")
    run_logged_trial(load_config(), SPEC, root / "pq", rows_name="trial.parquet")
    run_logged_trial(load_config(), SPEC, root / "csv")
    return root / "pq", root / "csv"


def test_the_parquet_rows_are_the_computed_float64_with_units_and_the_csv_is_them_to_9_digits(both):
    pq_dir, csv_dir = both
    assert not (pq_dir / "trial.csv").exists() and rows_file(pq_dir) == pq_dir / "trial.parquet"
    computed: list = []
    run_trial(load_config(), SPEC, on_rows=computed.append)
    table = pq.read_table(pq_dir / "trial.parquet")
    assert table.column_names == list(COLUMNS)
    for j, c in enumerate(COLUMNS):
        field = table.schema.field(c)
        assert field.type == pa.float64() and field.metadata[b"unit"].decode() == UNITS[c]
        assert np.array_equal(table.column(c).to_numpy(), computed[0][:, j], equal_nan=True), c
    a, b = read_rows(pq_dir / "trial.csv"), read_rows(csv_dir / "trial.csv")  # trial.csv: read from the parquet
    assert a.exact and not b.exact
    for c in COLUMNS:
        ok = np.isfinite(a[c])
        assert np.array_equal(ok, np.isfinite(b[c])), c
        assert np.allclose(b[c][ok], a[c][ok], rtol=NINE_DIGITS_REL, atol=0.0), c


def test_the_completion_marker_lists_the_parquet_file_and_holds(both):
    pq_dir, _ = both
    marker = read_marker(pq_dir)
    assert [f["name"] for f in marker["files"]] == ["trial.parquet", "trial.jsonl"]
    assert marker["rows"] == len(read_rows(pq_dir / "trial.parquet")["t_s"])
    assert check_complete(pq_dir) is None


def test_replay_check_is_exact_on_a_parquet_trial_and_names_an_edited_column(both, tmp_path):
    pq_dir, _ = both
    p = bbw("replay", str(pq_dir), "--check", "--quiet")
    assert p.returncode == 0, p.stdout + p.stderr
    edited = tmp_path / "edited"
    shutil.copytree(pq_dir, edited)
    t = pq.read_table(edited / "trial.parquet")
    gap = t.column("gap_m").to_numpy().copy()
    gap[500] = np.nextafter(gap[500], np.inf)  # one ulp: only an exact log can see it
    t = t.set_column(COLUMNS.index("gap_m"), t.schema.field("gap_m"), pa.array(gap))
    (edited / "trial.parquet").unlink()
    pq.write_table(t, edited / "trial.parquet")
    p = bbw("replay", str(edited), "--check", "--quiet")
    assert p.returncode == 1, p.stdout + p.stderr
    assert "gap_m" in p.stdout + p.stderr and "row 500" in p.stdout + p.stderr


def test_plot_export_and_fit_read_a_parquet_trial(both, tmp_path):
    pq_dir, _ = both
    work = tmp_path / "t"
    shutil.copytree(pq_dir, work)
    p = bbw("plot", str(work), "--png", str(tmp_path / "t.png"))
    assert p.returncode == 0 and (tmp_path / "t.png").stat().st_size > 0, p.stderr
    p = bbw("export", str(work), "--format", "parquet", "--out", str(tmp_path / "x.parquet"))
    assert p.returncode == 0, p.stderr
    exported = pq.read_table(tmp_path / "x.parquet")
    logged = read_rows(work / "trial.parquet")
    assert np.array_equal(exported.column("gap_m").to_numpy(), logged["gap_m"], equal_nan=True)
    p = bbw("fit", str(work), "--feel", "booster", "--out", str(tmp_path / "feel.yaml"))
    assert p.returncode == 0, p.stderr


def test_a_corrupt_parquet_is_one_line_exit_2_for_each_reader(both, tmp_path):
    pq_dir, _ = both
    bad = tmp_path / "bad"
    shutil.copytree(pq_dir, bad)
    data = (bad / "trial.parquet").read_bytes()
    (bad / "trial.parquet").write_bytes(data[: len(data) // 2])  # cut, as a crash or a full disk would
    for args in (
        ("replay", str(bad), "--check", "--quiet"),
        ("plot", str(bad), "--png", str(tmp_path / "b.png")),
        ("export", str(bad), "--format", "parquet", "--out", str(tmp_path / "b.parquet")),
        ("fit", str(bad), "--feel", "linear"),
    ):
        p = bbw(*args)
        lines = [ln for ln in p.stderr.strip().splitlines() if ln]
        assert p.returncode == 2 and len(lines) == 1, f"{args[0]}: exit {p.returncode}: {p.stderr}"
        assert "trial.parquet" in lines[0] and "Traceback" not in p.stderr, lines[0]


def test_a_session_in_parquet_scores_as_its_logs_say_and_analyses(tmp_path):
    """Scores from memory are the scores of the rows on disk: the summary is what analyze and a re-score
    from the files give; replay --check holds over the whole session."""
    from bbw_sim.session.runner import run_session
    from bbw_sim.study.chunks import quiet_output

    proto = tmp_path / "small.yaml"
    proto.write_text(SMALL)
    with quiet_output():
        rc = run_session(
            load_config(),
            subject="01",
            protocol=str(proto),
            out=tmp_path / "logs",
            seed=5,
            resume=False,
            driver=3,
            quiet=True,
            rows_name="trial.parquet",
        )
    assert rc == 0
    ses = tmp_path / "logs" / "sub-01" / "ses-01"
    trials = sorted(ses.glob("trial-*"))
    assert len(trials) == SMALL_TRIALS
    assert all((t / "trial.parquet").is_file() and not (t / "trial.csv").exists() for t in trials)
    p = bbw("replay", str(ses), "--check", "--quiet")
    assert p.returncode == 0, p.stdout + p.stderr
    p = bbw("analyze", str(ses), "--out", str(tmp_path / "an"))
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "an" / "table1.csv").is_file()
    # the summary's phase-plane figures are those of the rows on disk, to the last bit
    from bbw_sim.analysis.phaseplane import trial_phase_plane

    with open(ses / "summary.csv", newline="") as f:
        rows = {r["folder"]: r for r in csv.DictReader(f)}
    for t in trials:
        pp = trial_phase_plane(read_rows(rows_file(t)))
        logged = rows[t.name]
        for column, value in (
            ("peak_stroke_m", pp.peak_depression_m),
            ("peak_stroke_rate_m_s", pp.peak_speed_m_s),
            ("phase_plane_area_m2_s", pp.area_m2_s),
        ):
            got = math.nan if logged[column] == "" else float(logged[column])
            want = math.nan if value is None else float(value)
            assert got == want or (math.isnan(got) and math.isnan(want)), (t.name, column, got, want)
