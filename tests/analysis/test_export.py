"""``bbw-sim export``: a trial or a session as ASAM MDF 4 (asammdf) or Parquet (pyarrow).

Every file written is read back with the other side's own reader (``asammdf.MDF``,
``pyarrow.parquet.read_table``, pandas) and compared with trial.csv parsed here with
``csv`` and ``float()`` (not through the exporter's reader): the same float64 bits, the
units of ``bbw_sim.trial.UNITS``, the metadata and events of trial.jsonl, a session's
summary.csv.  Bad input is one line on stderr and exit status 2, and leaves no file.
"""

from __future__ import annotations

import csv
import json
import shutil
import textwrap
from pathlib import Path

import asammdf  # noqa: E402 - required dependencies (pyproject.toml): a missing install fails, never skips
import numpy as np
import pyarrow.parquet as pq  # noqa: E402
import pytest
from test_session import bbw

from bbw_sim.cli import main
from bbw_sim.trial import UNITS

TINY = textwrap.dedent("""\
    name: tiny
    description: three trials for the export tests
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
        models: [3]
        situations: [emergency-dry, emergency-wet]
        repeats: 1
        ask_road: true
        target_minutes: 1
""")
TINY_TRIALS = 3


@pytest.fixture(scope="module")
def session_src(tmp_path_factory) -> Path:
    """A real session of three simulated trials (bbw-sim session), never written to by the tests."""
    root = tmp_path_factory.mktemp("export_src")
    proto = root / "tiny.yaml"
    proto.write_text(TINY)
    p = bbw("session", "--subject", "01", "--protocol", str(proto), "--out", str(root / "logs"), "--quiet")
    assert p.returncode == 0, p.stderr
    return root / "logs" / "sub-01" / "ses-01"


@pytest.fixture
def session(session_src, tmp_path) -> Path:
    """A copy of the session for one test (exports write beside their input by default)."""
    dst = tmp_path / "logs" / "sub-01" / "ses-01"
    shutil.copytree(session_src, dst, ignore=shutil.ignore_patterns(".lock"))
    return dst


def trial_folders(ses: Path) -> list[Path]:
    with open(ses / "summary.csv", newline="") as f:
        return [ses / r["folder"] for r in csv.DictReader(f)]


def parse_csv(path: Path) -> dict[str, np.ndarray]:
    """trial.csv by the book: the header's names, every cell through float()."""
    with open(path, newline="") as f:
        r = csv.reader(f)
        header = next(r)
        cols = list(zip(*[[float(c) for c in row] for row in r]))
    return {name: np.array(col, dtype=np.float64) for name, col in zip(header, cols)}


def events_of(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "trial.jsonl").read_text().splitlines() if line.strip()]


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return (
        a.dtype == b.dtype == np.float64 and a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))
    )


def run(capsys, *args: str) -> tuple[int, str, str]:
    rc = main(["export", *args])
    out = capsys.readouterr()
    return rc, out.out, out.err


# ------------------------------------------------------------------ one trial
def test_a_trial_as_mf4_has_every_column_bit_for_bit_with_its_unit_and_its_metadata_and_events(session, capsys):
    trial = trial_folders(session)[1]
    rc, out, err = run(capsys, str(trial), "--format", "mf4")
    assert rc == 0, err
    mf4 = trial / "trial.mf4"  # the default: beside the log, in the trial's folder
    assert str(mf4) in out and mf4.is_file()
    want = parse_csv(trial / "trial.csv")
    assert "enabled" in want or len(want) >= 25  # by name: whatever columns the log has
    evs = events_of(trial)
    with asammdf.MDF(mf4) as m:
        assert m.version.startswith("4.")
        names = [g.channel_group.acq_name for g in m.groups]
        assert names == [trial.name, f"{trial.name} events"]
        for col, values in want.items():
            s = m.get(col, group=0, raw=True)
            assert same_bits(s.samples, values), col
            assert s.unit == UNITS.get(col, ""), col
            assert same_bits(s.timestamps, want["t_s"])  # the master channel is the trial time
        assert m.get("phase", group=0).samples[0].decode() in {"IDLE", "PRACTICE", "FOLLOWING"}  # value-to-text
        assert json.loads(m.groups[0].channel_group.comment) == evs[0]
        props = m.header._common_properties
        assert (props["model"], props["situation"], props["seed"]) == (
            str(evs[0]["model"]),
            evs[0]["situation"],
            str(evs[0]["seed"]),
        )
        assert props["config_sha256"] == evs[0]["config_sha256"]
        assert f"model {evs[0]['model']}" in m.header.description
        att = {a.file_name: a for a in m.attachments}
        assert m.extract_attachment(list(att).index("trial.jsonl"))[0] == (trial / "trial.jsonl").read_bytes()
        info = json.loads(m.extract_attachment(list(att).index("bbw_sim_export.json"))[0])
        assert info["kind"] == "trial" and info["notes"] == []
        timed = evs[1:]
        assert [(e.name, e.value, json.loads(e.comment)) for e in m.events] == [
            (e["event"], e["t_s"], e) for e in timed
        ]
        assert all(e.scopes == [0] for e in m.events)
        assert [x.decode() for x in m.get("event", group=1).samples] == [e["event"] for e in timed]
        assert [json.loads(x) for x in m.get("event_json", group=1).samples] == timed
        assert list(m.get("event", group=1).timestamps) == [e["t_s"] for e in timed]


def test_a_trial_as_parquet_has_every_column_bit_for_bit_units_in_fields_metadata_in_the_schema(session, capsys):
    import pandas as pd

    trial = trial_folders(session)[2]
    rc, _out, err = run(capsys, str(trial), "--format", "parquet")
    assert rc == 0, err
    path = trial / "trial.parquet"
    want = parse_csv(trial / "trial.csv")
    t = pq.read_table(path)
    assert t.column_names == list(want)  # no trial column for a single trial
    for col, values in want.items():
        assert same_bits(t.column(col).to_numpy(), values), col
        assert t.schema.field(col).metadata == {b"unit": UNITS.get(col, "").encode()}, col
    meta = t.schema.metadata
    evs = events_of(trial)
    trials = json.loads(meta[b"bbw_sim.trials"])
    assert trials == [{"trial": 2, "folder": trial.name, "metadata": evs[0], "events": evs[1:]}]
    assert json.loads(meta[b"bbw_sim.export"])["kind"] == "trial"
    df = pd.read_parquet(path)  # pandas reads it as one plain table
    assert df.shape == (len(want["t_s"]), len(want)) and same_bits(
        df["pedal_force_n"].to_numpy(), want["pedal_force_n"]
    )


# ------------------------------------------------------------------ a session
def test_a_session_as_mf4_is_one_group_per_trial_with_the_summary_attached(session, capsys):
    rc, out, err = run(capsys, str(session), "--format", "mf4")
    assert rc == 0, err
    folders = trial_folders(session)
    assert len(folders) == TINY_TRIALS
    for f in folders:  # progress: one line per trial
        assert f.name in out
    with asammdf.MDF(session / "session.mf4") as m:
        groups = {g.channel_group.acq_name: i for i, g in enumerate(m.groups)}
        assert list(groups) == [n for f in folders for n in (f.name, f"{f.name} events")]
        for f in folders:
            g = groups[f.name]
            want = parse_csv(f / "trial.csv")
            assert [c.name for c in m.groups[g].channels] == ["time", *want]
            for col, values in want.items():
                s = m.get(col, group=g, raw=True)
                assert same_bits(s.samples, values), (f.name, col)
                assert s.unit == UNITS.get(col, "")
            assert json.loads(m.groups[g].channel_group.comment) == events_of(f)[0]
            assert {e.name for e in m.events if e.scopes == [g]} == {e["event"] for e in events_of(f)[1:]}
        att = [a.file_name for a in m.attachments]
        for name in ("summary.csv", "session.json", "columns.json", "session.jsonl"):
            assert m.extract_attachment(att.index(name))[0] == (session / name).read_bytes(), name
        for f in folders:
            assert m.extract_attachment(att.index(f"{f.name}.jsonl"))[0] == (f / "trial.jsonl").read_bytes()
        info = json.loads((session / "session.json").read_text())
        assert m.header.subject == "sub-01" and m.header._common_properties["seed"] == str(info["seed"])
        assert "config_resolved" not in m.header._common_properties  # too big for a header: in session.json


def test_a_session_as_parquet_is_one_table_with_a_trial_column(session, capsys):
    import pandas as pd

    rc, _out, err = run(capsys, str(session), "--format", "parquet", "--quiet")
    assert rc == 0, err
    path = session / "session.parquet"
    t = pq.read_table(path)
    assert t.column_names[0] == "trial"
    folders = trial_folders(session)
    assert pq.ParquetFile(path).num_row_groups == len(folders)  # one row group per trial
    trial = t.column("trial").to_numpy()
    with open(session / "summary.csv", newline="") as f:
        indices = [int(r["trial"]) for r in csv.DictReader(f)]
    assert sorted(set(trial.tolist())) == sorted(indices)
    for index, f in zip(indices, folders):
        want = parse_csv(f / "trial.csv")
        rows = trial == index
        for col, values in want.items():
            assert same_bits(t.column(col).to_numpy()[rows], values), (f.name, col)
            assert t.schema.field(col).metadata[b"unit"] == UNITS.get(col, "").encode()
    meta = t.schema.metadata
    assert meta[b"summary.csv"] == (session / "summary.csv").read_bytes()
    assert json.loads(meta[b"session.json"]) == json.loads((session / "session.json").read_text())
    trials = json.loads(meta[b"bbw_sim.trials"])
    assert [(x["trial"], x["folder"], x["metadata"]) for x in trials] == [
        (i, f.name, events_of(f)[0]) for i, f in zip(indices, folders)
    ]
    df = pd.read_parquet(path)
    summary = pd.read_csv(session / "summary.csv")
    joined = df.merge(summary[["trial", "model", "situation"]], on="trial")  # the R / pandas way to the conditions
    assert len(joined) == len(df) and set(joined["model"]) == set(summary["model"])


# ------------------------------------------------------------------ never overwritten, bad input
def test_an_existing_out_is_refused_in_one_line_and_left_as_it_was(session, capsys, tmp_path):
    out = tmp_path / "x.mf4"
    out.write_bytes(b"mine")
    rc, _o, err = run(capsys, str(trial_folders(session)[0]), "--format", "mf4", "--out", str(out))
    assert rc == 2 and out.read_bytes() == b"mine"
    assert err.count("\n") == 1 and str(out) in err and "never overwritten" in err
    rc, _o, _e = run(capsys, str(session), "--format", "parquet")
    assert rc == 0
    first = (session / "session.parquet").read_bytes()
    rc, _o, err = run(capsys, str(session), "--format", "parquet")
    assert rc == 2 and err.count("\n") == 1 and "session.parquet already exists" in err
    assert (session / "session.parquet").read_bytes() == first
    rc, _o, err = run(capsys, str(session), "--format", "mf4", "--out", str(tmp_path / "s.parquet"))
    assert rc == 2 and err.count("\n") == 1 and ".mf4" in err
    assert not list(tmp_path.glob(".*.part")) and not list(session.glob(".*.part"))


def _one_line(err: str, *parts: str) -> None:
    assert err.count("\n") == 1 and err.startswith("bbw-sim"), err
    for p in parts:
        assert p in err, (p, err)


def test_a_corrupt_trial_csv_names_the_file_and_line_and_writes_nothing(session, capsys):
    trial = trial_folders(session)[1]
    lines = (trial / "trial.csv").read_text().splitlines(keepends=True)
    lines[4] = lines[4].replace(",", ",x", 1)
    (trial / "trial.csv").write_text("".join(lines))
    for fmt in ("mf4", "parquet"):
        rc, _o, err = run(capsys, str(trial), "--format", fmt)
        assert rc == 2
        _one_line(err, str(trial / "trial.csv"), "line 5")
        rc, _o, err = run(capsys, str(session), "--format", fmt)  # the same from its session
        assert rc == 2
        _one_line(err, str(trial / "trial.csv"), "line 5")
    assert not [p for p in session.rglob("*") if p.suffix in (".mf4", ".parquet", ".part")]


def test_a_torn_last_row_is_left_out_and_said(session, capsys):
    trial = trial_folders(session)[0]
    want = parse_csv(trial / "trial.csv")
    with open(trial / "trial.csv", "a") as f:
        f.write("1.5,0.01,0.")  # a crash cut the last row
    rc, _o, err = run(capsys, str(trial), "--format", "parquet")
    assert rc == 0
    assert "incomplete" in err and "last row" in err  # its marker no longer fits, and the torn row
    t = pq.read_table(trial / "trial.parquet")
    assert same_bits(t.column("t_s").to_numpy(), want["t_s"])
    assert any(
        "trial.complete.json" in n or "SHA-256" in n or "bytes" in n
        for n in json.loads(t.schema.metadata[b"bbw_sim.export"])["notes"]
    )


def test_a_column_without_a_known_unit_is_exported_by_name_and_said(session, capsys):
    trial = trial_folders(session)[0]
    lines = (trial / "trial.csv").read_text().splitlines(keepends=True)
    lines = [lines[0].rstrip("\n") + ",new_thing_n\n"] + [ln.rstrip("\n") + ",1.25\n" for ln in lines[1:]]
    (trial / "trial.csv").write_text("".join(lines))
    rc, _o, err = run(capsys, str(trial), "--format", "mf4")
    assert rc == 0 and "new_thing_n" in err
    with asammdf.MDF(trial / "trial.mf4") as m:
        s = m.get("new_thing_n", group=0)
        assert s.unit == "" and set(s.samples.tolist()) == {1.25}


def test_not_a_trial_nor_a_session_and_other_bad_input_are_one_line_exit_2(session, capsys, tmp_path):
    rc, _o, err = run(capsys, str(tmp_path), "--format", "mf4")
    assert rc == 2
    _one_line(err, str(tmp_path), "neither a trial folder")
    rc, _o, err = run(capsys, str(tmp_path / "nowhere"), "--format", "parquet")
    assert rc == 2
    _one_line(err, "nowhere", "does not exist")
    half = tmp_path / "half"
    half.mkdir()
    shutil.copy(trial_folders(session)[0] / "trial.csv", half / "trial.csv")
    rc, _o, err = run(capsys, str(half), "--format", "mf4")
    assert rc == 2
    _one_line(err, str(half / "trial.jsonl"), "missing")
    shutil.rmtree(trial_folders(session)[2])  # summary.csv names a trial that is gone
    rc, _o, err = run(capsys, str(session), "--format", "parquet")
    assert rc == 2
    _one_line(err, str(session / "summary.csv"), "line 4")
    from bbw_sim.analysis.export import export
    from bbw_sim.errors import UserError

    with pytest.raises(UserError, match="unknown export format 'xlsx'"):
        export(session, "xlsx")


def test_the_cli_says_bad_input_in_one_line_on_stderr_with_exit_2(tmp_path):
    """The real command line: argparse's unknown format, and a folder that is no log."""
    p = bbw("export", str(tmp_path), "--format", "xlsx")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "invalid choice: 'xlsx'" in p.stderr
    p = bbw("export", str(tmp_path), "--format", "mf4")
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "neither a trial folder" in p.stderr
    assert "Traceback" not in p.stderr
