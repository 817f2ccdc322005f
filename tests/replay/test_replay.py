"""``bbw-sim replay --check``: a logged trial re-run from its inputs comes out exactly as logged,
and a log whose one input or output was edited fails naming that column and row.

The real-time half (a trial from the CI bus, and its edited copies) is in tests/timebase/test_rig_loop.py, which
runs such a trial anyway.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from test_session import SMALL, SMALL_TRIALS, bbw

from bbw_sim.config import load_config
from bbw_sim.io.triallog import read_rows
from bbw_sim.replay.check import check_trial, trial_folders
from bbw_sim.timebase.simulated import run_logged_trial
from bbw_sim.trial import COLUMNS, EXACT_COLUMNS, TrialSpec


@pytest.fixture(scope="module")
def trial(tmp_path_factory) -> Path:
    """Model 2 in an emergency on a wet road: ABS cycling, the pedal pulsing, the controller slewing."""
    out = tmp_path_factory.mktemp("replay") / "t"
    run_logged_trial(load_config(), TrialSpec(2, "emergency-wet", 3, 4), out)
    return out


def edit(src: Path, dst: Path, row: int, column: str, value: str) -> Path:
    """A copy of trial ``src`` whose data row ``row`` has ``value`` in ``column`` (the text as written)."""
    shutil.copytree(src, dst)
    lines = (dst / "trial.csv").read_text().split("\n")
    j = lines[0].split(",").index(column)
    cells = lines[row + 1].split(",")
    cells[j] = value
    lines[row + 1] = ",".join(cells)
    (dst / "trial.csv").write_text("\n".join(lines))
    return dst


def test_the_exact_columns_read_back_as_the_floats_the_core_consumed(tmp_path):
    cfg, spec = load_config(), TrialSpec(1, "emergency-dry", 2)
    from bbw_sim.timebase.simulated import run_trial

    rows = []
    run_trial(cfg, spec, on_row=rows.append)
    run_logged_trial(cfg, spec, tmp_path / "t")
    d = read_rows(tmp_path / "t" / "trial.csv")
    for c in EXACT_COLUMNS:
        logged = d[c]
        consumed = np.array([getattr(r, c) for r in rows])
        assert np.array_equal(logged, consumed), f"{c}: written with too few digits to read back exactly"
    assert set(np.unique(d["enabled"])) == {1.0}, "simulated time: torque is always allowed"
    assert list(d) == list(COLUMNS)


def test_a_simulated_trial_replays_exactly_in_both_passes(trial):
    res = check_trial(trial)
    assert set(res.passes) == {"core", "closed loop"}
    for name, cols in res.passes.items():
        assert [c.column for c in cols] == list(COLUMNS)
        bad = [(c.column, c.first_row, c.logged, c.replayed) for c in cols if not c.exact]
        assert not bad, f"{name}: {bad}"
        assert max(c.max_abs_diff for c in cols) == 0.0
    assert res.rows == len(read_rows(trial / "trial.csv")["t_s"]) > 5000


@pytest.mark.parametrize(
    "column, shift", [("pedal_stroke_m", 1e-4), ("enabled", None), ("gap_m", 0.01), ("motor_torque_nm", 0.5)]
)
def test_an_edited_column_fails_the_check_naming_it_and_its_row(trial, tmp_path, column, shift):
    d = read_rows(trial / "trial.csv")
    row = 6000  # inside the emergency, the ABS at work
    old = float(d[column][row])
    new = "0" if shift is None else repr(old + shift)
    bad = edit(trial, tmp_path / "bad", row, column, new)
    res = check_trial(bad)
    name, first = res.first_difference()
    assert (first.column, first.first_row) == (column, row), (name, first)
    assert first.logged == float(new)
    p = bbw("replay", str(bad), "--check", "--quiet")
    assert p.returncode == 1, p.stderr
    err = [ln for ln in p.stderr.splitlines() if "replay differs" in ln]
    assert len(err) == 1 and column in err[0] and f"line {row + 2}" in err[0], p.stderr


def test_an_edited_stroke_changes_what_the_core_computes_from_it(trial, tmp_path):
    """The core's pass alone (logged inputs in): the stroke's edit shows in the columns derived from it."""
    bad = edit(trial, tmp_path / "bad", 4000, "pedal_stroke_m", "0.05")
    core = {c.column: c for c in check_trial(bad).passes["core"]}
    assert core["pedal_stroke_m"].exact, "the core's pass feeds the logged stroke in: it cannot differ"
    assert core["pedal_velocity_m_s"].first_row == 4000
    assert core["pedal_force_n"].first_row == 4000


def test_a_simulated_session_replays_exactly(tmp_path):
    proto = tmp_path / "small.yaml"
    proto.write_text(SMALL)
    out = tmp_path / "logs"
    p = bbw("session", "--subject", "r1", "--protocol", str(proto), "--out", str(out), "--seed", "11", "--quiet")
    assert p.returncode == 0, p.stderr
    ses = out / "sub-r1" / "ses-01"
    assert len(trial_folders(ses)) == SMALL_TRIALS
    p = bbw("replay", str(ses), "--check")
    assert p.returncode == 0, p.stdout + p.stderr
    assert f"{SMALL_TRIALS} trial(s)" in p.stdout and "replays exactly" in p.stdout
    p = bbw("replay", str(ses), "--check", "--trial", "3", "--quiet")
    assert p.returncode == 0 and "1 trial(s)" in p.stdout, p.stderr
    p = bbw("replay", str(ses), "--check", "--trial", "99")
    assert p.returncode == 2 and "no trial 99" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def _one_line(p: subprocess.CompletedProcess, *words: str) -> None:
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_bad_input_is_one_line_exit_2(trial, tmp_path):
    _one_line(bbw("replay", str(tmp_path / "nowhere"), "--check"), "does not exist")
    (tmp_path / "empty").mkdir()
    _one_line(bbw("replay", str(tmp_path / "empty"), "--check"), "neither a trial folder")
    _one_line(bbw("replay", str(trial)), "--check")
    corrupt = edit(trial, tmp_path / "corrupt", 100, "gap_m", "12x4")
    _one_line(bbw("replay", str(corrupt), "--check"), "trial.csv", "line 102")
    newer = shutil.copytree(trial, tmp_path / "newer")
    lines = (newer / "trial.jsonl").read_text().splitlines()
    ev = json.loads(lines[0])
    ev["log_format"] = 99
    (newer / "trial.jsonl").write_text("\n".join([json.dumps(ev)] + lines[1:]) + "\n")
    _one_line(bbw("replay", str(newer), "--check"), "trial.jsonl", "newer")
    old = shutil.copytree(trial, tmp_path / "old")
    del ev["log_format"], ev["config_resolved"]
    (old / "trial.jsonl").write_text("\n".join([json.dumps(ev)] + lines[1:]) + "\n")
    _one_line(bbw("replay", str(old), "--check"), "trial.jsonl", "log format 1")
    broken = shutil.copytree(trial, tmp_path / "broken")
    ev = json.loads(lines[0])
    ev["config_resolved"]["vehicle"]["gravity_m_s2"] = "heavy"
    (broken / "trial.jsonl").write_text("\n".join([json.dumps(ev)] + lines[1:]) + "\n")
    _one_line(bbw("replay", str(broken), "--check"), "config_resolved.vehicle")


def test_a_crashed_trial_replays_the_rows_it_kept(trial, tmp_path):
    cut = shutil.copytree(trial, tmp_path / "cut")
    text = (cut / "trial.csv").read_text()
    (cut / "trial.csv").write_text(text[: len(text) // 2])  # a crash mid-row
    (cut / "trial.complete.json").unlink()
    res = check_trial(cut)
    assert res.exact and any("last row" in n or "cut" in n for n in res.notes), res.notes


@pytest.mark.parametrize(
    "verb",
    [
        ("replay", "{t}", "--check"),
        ("plot", "{t}", "--png", "{o}/x.png"),
        ("export", "{t}", "--format", "parquet", "--out", "{o}/x.parquet"),
        ("fit", "{t}", "--feel", "linear"),
    ],
)
def test_every_reader_refuses_a_log_of_a_newer_format_in_one_line(trial, tmp_path, verb):
    newer = shutil.copytree(trial, tmp_path / "newer")
    lines = (newer / "trial.jsonl").read_text().splitlines()
    ev = json.loads(lines[0])
    ev["log_format"] = 3
    (newer / "trial.jsonl").write_text("\n".join([json.dumps(ev)] + lines[1:]) + "\n")
    args = [a.format(t=newer, o=tmp_path) for a in verb]
    _one_line(bbw(*args), "trial.jsonl line 1", "newer")
    assert not any(tmp_path.glob("x.*")), "nothing is written from a log this version cannot read"
