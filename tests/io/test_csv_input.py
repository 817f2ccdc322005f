"""Every CSV reader accepts what other tools write: CR LF line ends (Python's ``csv`` module's default,
Windows tools) and a UTF-8 byte-order mark (Excel's "CSV UTF-8"), with the same result as the LF file
without a mark.  A row cut mid-line is still dropped and said so, CR LF or not.

One simulated session (bbw-sim session, simulated time) is the source; each variant is a copy whose
trial.csv, summary.csv and participants.tsv are rewritten, and each reader / verb reads both."""

from __future__ import annotations

import csv
import io
import shutil
import textwrap
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from bbw_sim.cli import main
from bbw_sim.config import load_config
from bbw_sim.errors import LogError
from bbw_sim.io.session import SessionFolder, update_participants
from bbw_sim.io.triallog import read_rows
from bbw_sim.session.runner import run_session

TINY = textwrap.dedent("""\
    name: tiny
    description: three trials for the CSV input tests
    break_s: 300
    estimate: {rating_prompt_s: 4.0, trial_setup_s: 1.0}
    practice:
      models: [1]
      situations: [gentle-dry]
      simulated_trials: 1
      ask_road: false
    experiments:
      - name: awareness
        description: road question after each trial
        models: [4]
        situations: [emergency-dry, emergency-wet]
        repeats: 1
        ask_road: true
        target_minutes: 1
""")
BOM = b"\xef\xbb\xbf"
#: the variants other than the plain one (LF, no byte-order mark)
VARIANTS = ("crlf", "bom", "bom-crlf")
TEXT_TABLES = ("*.csv", "*.tsv")


def _rewrite(path: Path, variant: str) -> None:
    """``path`` (a CSV or TSV) as ``variant`` writes it: the same cells, only the line ends and the
    byte-order mark differ.  "crlf" is Python's csv module with its defaults."""
    delim = "\t" if path.suffix == ".tsv" else ","
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f, delimiter=delim))
    buf = io.StringIO(newline="")
    csv.writer(buf, delimiter=delim, **({} if "crlf" in variant else {"lineterminator": "\n"})).writerows(rows)
    data = buf.getvalue().encode("utf-8")
    path.write_bytes((BOM if "bom" in variant else b"") + data)


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    """{variant: its logs folder}; "lf" is the plain one.  Each holds sub-01/ses-01 and participants.tsv."""
    root = tmp_path_factory.mktemp("csv_input")
    proto = root / "tiny.yaml"
    proto.write_text(TINY)
    src = root / "src"
    assert run_session(load_config(), subject="01", protocol=str(proto), out=src, seed=3, resume=False, quiet=True) == 0
    out = {}
    for variant in ("lf", *VARIANTS):
        dst = root / variant
        shutil.copytree(src, dst, ignore=shutil.ignore_patterns(".lock"))
        for pattern in TEXT_TABLES:
            for p in sorted(dst.rglob(pattern)):
                _rewrite(p, variant)
        out[variant] = dst
    assert b"\r" not in (out["lf"] / "sub-01" / "ses-01" / "summary.csv").read_bytes()
    assert b"\r\n" in next((out["crlf"] / "sub-01" / "ses-01").glob("trial-*/trial.csv")).read_bytes()
    return out


def ses(logs_dir: Path) -> Path:
    return logs_dir / "sub-01" / "ses-01"


def trial_folders(logs_dir: Path) -> list[Path]:
    return sorted(p for p in ses(logs_dir).glob("trial-*") if p.is_dir())


def experiment_trial(logs_dir: Path) -> Path:
    """The emergency-dry trial (model 4, nominal stiffness): a brake application to fit and to check."""
    return next(p for p in trial_folders(logs_dir) if p.name.endswith("emergency-dry"))


def same_rows(a: dict, b: dict) -> bool:
    return list(a) == list(b) and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)


def cli(capsys, *args: str) -> tuple[int, str, str]:
    rc = main(list(args))
    got = capsys.readouterr()
    return rc, got.out, got.err


# ------------------------------------------------------------------ the trial log reader
@pytest.mark.parametrize("variant", VARIANTS)
def test_read_rows_reads_crlf_and_a_bom_as_the_plain_file(logs, variant):
    for plain, other in zip(trial_folders(logs["lf"]), trial_folders(logs[variant]), strict=True):
        a, b = read_rows(plain / "trial.csv"), read_rows(other / "trial.csv")
        assert same_rows(a, b) and len(a["t_s"]) > 100
        assert a.notes == b.notes == []


@pytest.mark.parametrize("variant", ("lf", *VARIANTS))
def test_a_row_cut_mid_line_is_still_dropped_and_said(logs, variant, tmp_path):
    src = experiment_trial(logs[variant]) / "trial.csv"
    data = src.read_bytes()
    whole = read_rows(src)
    nl = b"\r\n" if "crlf" in variant else b"\n"
    last = data.rstrip(b"\n").rstrip(b"\r").rfind(nl) + len(nl)  # the start of the last row
    for cut in (last + 5, len(data) - 1):  # mid-row; and (CR LF) between its CR and its LF, or before the LF
        p = tmp_path / f"cut{cut}.csv"
        p.write_bytes(data[:cut])
        notes: list[str] = []
        rows = read_rows(p, notes)
        assert notes == [f"{p.name}: last row is incomplete (cut by a crash or a full disk), dropped"]
        assert same_rows(rows, {k: v[:-1] for k, v in whole.items()})


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_stray_cr_or_a_bom_inside_is_still_a_corrupt_log(logs, variant, tmp_path):
    data = (experiment_trial(logs[variant]) / "trial.csv").read_bytes()
    nl = b"\r\n" if "crlf" in variant else b"\n"
    lines = data.split(nl)
    p = tmp_path / "bad.csv"
    p.write_bytes(nl.join([*lines[:3], lines[3].replace(b",", b"\r,", 1), *lines[4:]]))
    with pytest.raises(LogError, match=r"line 4: .* is not a number \(corrupt log\)"):
        read_rows(p)
    p.write_bytes(nl.join([*lines[:3], BOM + lines[3], *lines[4:]]))
    with pytest.raises(LogError, match=r"line 4: .* is not a number \(corrupt log\)"):
        read_rows(p)


# ------------------------------------------------------------------ the verbs
@pytest.mark.parametrize("variant", VARIANTS)
def test_fit_of_a_crlf_or_bom_log_is_the_fit_of_the_plain_one(logs, variant, capsys, tmp_path):
    fits = []
    for v in ("lf", variant):
        out = tmp_path / f"{v}.yaml"
        rc, _, err = cli(
            capsys, "fit", str(experiment_trial(logs[v]) / "trial.csv"), "--feel", "linear", "--out", str(out)
        )
        assert rc == 0, err
        fits.append(yaml.safe_load(out.read_text()))
    assert fits[0] == fits[1]


@pytest.mark.parametrize("variant", VARIANTS)
def test_replay_check_passes_on_a_crlf_or_bom_log(logs, variant, capsys):
    rc, out, err = cli(capsys, "replay", str(experiment_trial(logs[variant])), "--check", "--quiet")
    assert rc == 0, out + err
    rc0, out0, _ = cli(capsys, "replay", str(experiment_trial(logs["lf"])), "--check", "--quiet")
    assert rc0 == 0 and out.replace(str(logs[variant]), "LOGS") == out0.replace(str(logs["lf"]), "LOGS")


@pytest.mark.parametrize("variant", VARIANTS)
def test_plot_of_a_crlf_or_bom_log_is_the_plot_of_the_plain_one(logs, variant, capsys, tmp_path):
    from bbw_sim.analysis.plots import plot_session

    pngs = []
    for v in ("lf", variant):
        png = tmp_path / f"{v}.png"
        rc, _, err = cli(capsys, "plot", str(experiment_trial(logs[v])), "--png", str(png))
        assert rc == 0, err
        pngs.append(png.read_bytes())
    assert pngs[0] == pngs[1]
    drawn = [plot_session(ses(logs[v]), tmp_path / f"session-{v}.png").read_bytes() for v in ("lf", variant)]
    assert drawn[0] == drawn[1]


@pytest.mark.parametrize("variant", VARIANTS)
def test_analyze_of_crlf_or_bom_summaries_is_the_analysis_of_the_plain_ones(logs, variant, capsys, tmp_path):
    from bbw_sim.analysis.sessions import read_sessions

    a, b = read_sessions([logs["lf"]]), read_sessions([logs[variant]])
    assert a.problems == b.problems == []
    assert len(a.trials) == len(b.trials) == 2

    def strip(t: dict) -> dict:
        return {
            k: v.replace(str(logs[variant]), "LOGS").replace(str(logs["lf"]), "LOGS") if isinstance(v, str) else v
            for k, v in t.items()
        }

    assert [strip(t) for t in a.trials] == [strip(t) for t in b.trials]
    tables = []
    for v in ("lf", variant):
        rc, _, err = cli(capsys, "analyze", str(logs[v]), "--out", str(tmp_path / v))
        assert rc == 0, err
        tables.append((tmp_path / v / "table1.csv").read_bytes())
    assert tables[0] == tables[1]


@pytest.mark.parametrize("variant", VARIANTS)
def test_export_of_a_crlf_or_bom_log_has_the_values_of_the_plain_one(logs, variant, capsys, tmp_path):
    for what in ("trial", "session"):
        tables = []
        for v in ("lf", variant):
            src = experiment_trial(logs[v]) if what == "trial" else ses(logs[v])
            out = tmp_path / f"{what}-{v}.parquet"
            rc, _, err = cli(capsys, "export", str(src), "--format", "parquet", "--out", str(out), "--quiet")
            assert rc == 0, err
            tables.append(pq.read_table(out))
        a, b = tables
        assert a.column_names == b.column_names and a.num_rows == b.num_rows > 100
        for name in a.column_names:
            x, y = a.column(name).to_numpy(), b.column(name).to_numpy()
            assert x.dtype == y.dtype and np.array_equal(x.view(np.uint8), y.view(np.uint8)), name  # bit for bit


# ------------------------------------------------------------------ the session files
@pytest.mark.parametrize("variant", VARIANTS)
def test_a_sessions_summary_reads_the_same_crlf_or_bom(logs, variant):
    rows = []
    for v in ("lf", variant):
        d = ses(logs[v])
        rows.append(SessionFolder(d.parents[1], "01", d.name.removeprefix("ses-")).read_summary())
    assert rows[0] == rows[1] and len(rows[0]) == 3


@pytest.mark.parametrize("variant", VARIANTS)
def test_participants_tsv_with_crlf_or_a_bom_is_updated_not_doubled(logs, variant, tmp_path):
    tables = []
    for v in ("lf", variant):
        out = tmp_path / v
        shutil.copytree(logs[v], out)
        update_participants(out, "01", {"note": "again"})
        with open(out / "participants.tsv", newline="", encoding="utf-8") as f:
            tables.append(list(csv.DictReader(f, delimiter="\t")))
    assert tables[0] == tables[1]
    assert [r["participant_id"] for r in tables[1]] == ["sub-01"] and tables[1][0]["note"] == "again"
    assert not any(k.startswith("\ufeff") for k in tables[1][0])


def test_the_cli_fit_accepts_a_csv_python_wrote(logs, capsys, tmp_path):
    """The complaint as it came: a CSV that Python's csv module wrote (CR LF) refused by ``fit`` with
    ``'27\\r' is not a number (corrupt log)``.  It fits as the same CSV with LF line ends does."""
    rows = read_rows(experiment_trial(logs["lf"]) / "trial.csv")
    names = ("pedal_stroke_m", "pedal_velocity_m_s", "pedal_force_n")
    printed = []
    for name, ends in (("crlf.csv", {}), ("lf.csv", {"lineterminator": "\n"})):
        p = tmp_path / name
        with open(p, "w", newline="") as f:
            w = csv.writer(f, **ends)
            w.writerow(names)
            w.writerows(zip(*(map(repr, rows[c].tolist()) for c in names)))
        assert (b"\r\n" in p.read_bytes()) == (name == "crlf.csv")
        rc, out, err = cli(capsys, "fit", str(p), "--feel", "linear")
        assert rc == 0, err
        printed.append(out.replace(name, "DATA.csv"))
    assert printed[0] == printed[1]
