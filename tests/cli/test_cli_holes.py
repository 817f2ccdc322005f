"""The command line's holes: each is one line on stderr, exit 2, no traceback,
and nothing written.

* an empty (or blank) path never means "the current folder": refused for every path option;
* a seed or a model number is ASCII digits only (no spaces, sign, underscores, other scripts' digits);
* ``--seconds`` is a positive finite number (nan, inf, negative, zero refused by argparse);
* no writer overwrites: ``trial --plot`` refuses up front when OUT/trial.png exists, the figure writer
  itself refuses an existing file, ``--record-frames`` refuses a folder that already holds files and the
  frame recorder refuses to overwrite a frame, ``plant --stats`` / ``bench --json`` refuse an existing file.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from bbw_sim.cli import main
from bbw_sim.errors import UserError

REPO = Path(__file__).resolve().parents[2]
TRIAL = ["trial", "--model", "1", "--situation", "gentle-dry"]


def run_cli(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "bbw_sim", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        timeout=120,
    )


def assert_refused(p: subprocess.CompletedProcess, needle: str) -> None:
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    assert needle in lines[0], lines[0]
    assert "Traceback" not in p.stderr


@pytest.fixture(scope="module")
def logged_trial(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("holes") / "t"
    assert main([*TRIAL, "--out", str(out), "--quiet"]) == 0
    return out


EMPTY_PATHS = [
    [*TRIAL, "--out", ""],
    [*TRIAL, "--out", "   "],
    [*TRIAL, "--out", "o", "--record-frames", ""],
    [*TRIAL, "--out", "o", "--rig", ""],
    ["--config-dir", "", *TRIAL, "--out", "o"],
    ["--scenario", " ", *TRIAL, "--out", "o"],
    ["plot", ""],
    ["plot", "t", "--png", ""],
    ["plant", "--rig", "ci", "--log-dir", ""],
    ["plant", "--rig", "ci", "--stats", "\t"],
    ["bench", "--rig", "ci", "--out", ""],
    ["bench", "--rig", "ci", "--json", " "],
    ["init", ""],
]


@pytest.mark.parametrize("args", EMPTY_PATHS, ids=[" ".join(repr(a) for a in x[-2:]) for x in EMPTY_PATHS])
def test_an_empty_path_is_refused(tmp_path, args):
    """``--out ""`` used to write into the current folder; now no verb takes an empty or blank path."""
    p = run_cli(*args, cwd=tmp_path)
    assert_refused(p, "must not be empty")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "option, value, needle",
    [
        ("--seed", " 7 ", "bad seed ' 7 '"),
        ("--seed", "+7", "bad seed"),
        ("--seed", "1_000", "bad seed"),
        ("--seed", "\u0667", "bad seed"),  # Arabic-Indic seven: int() takes it
        ("--seed", "7\n", "bad seed"),
        ("--seed", str(2**63), "bad seed"),
        ("--model", "\u0663", "unknown model"),  # Arabic-Indic three
        ("--model", " 3", "unknown model"),
        ("--model", "+3", "unknown model"),
        ("--model", "\uff13", "unknown model"),  # fullwidth three
    ],
)
def test_numbers_are_ascii_digits_only(tmp_path, option, value, needle):
    args = [*TRIAL, "--out", str(tmp_path / "o"), option, value]
    if option == "--model":
        args = ["trial", "--model", value, "--situation", "gentle-dry", "--out", str(tmp_path / "o")]
    assert_refused(run_cli(*args), needle)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("verb", ["bench", "plant"])
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1", "0", "0.0", "1e999", " 5", "\u0665", "five"])
def test_seconds_must_be_a_positive_finite_number(verb, value):
    """``bench``/``plant --seconds nan`` used to end in a traceback; argparse refuses it now, before any bus."""
    assert_refused(run_cli(verb, "--rig", "ci", f"--seconds={value}"), "bad duration")


def test_trial_plot_refuses_an_existing_png_before_running(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "trial.png").write_bytes(b"an earlier figure")
    p = run_cli(*TRIAL, "--out", str(out), "--plot")
    assert_refused(p, "trial.png already exists")
    assert (out / "trial.png").read_bytes() == b"an earlier figure"
    assert sorted(x.name for x in out.iterdir()) == ["trial.png"]  # the trial never ran


def test_the_figure_writer_itself_never_overwrites(logged_trial, tmp_path):
    from bbw_sim.analysis.plots import plot_trial

    png = tmp_path / "f.png"
    assert plot_trial(logged_trial, png) == png
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    png.write_bytes(b"mine")
    with pytest.raises(UserError, match="already exists"):
        plot_trial(logged_trial, png)
    assert png.read_bytes() == b"mine"
    with pytest.raises(UserError, match="unknown figure format"):
        plot_trial(logged_trial, tmp_path / "f.xyz")
    assert not (tmp_path / "f.xyz").exists()
    with pytest.raises(UserError, match="cannot write"):
        plot_trial(logged_trial, tmp_path / "missing-folder" / "f.png")


def test_plot_verb_refuses_an_existing_png(logged_trial, tmp_path):
    png = tmp_path / "p.png"
    png.write_bytes(b"mine")
    assert_refused(run_cli("plot", str(logged_trial), "--png", str(png)), "already exists")
    assert png.read_bytes() == b"mine"


def test_record_frames_refuses_a_folder_that_holds_files(tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "frame_000001.png").write_bytes(b"an earlier recording")
    p = run_cli(*TRIAL, "--out", str(tmp_path / "o"), "--record-frames", str(frames))
    assert_refused(p, "not empty")
    assert (frames / "frame_000001.png").read_bytes() == b"an earlier recording"
    assert not (tmp_path / "o").exists()
    (tmp_path / "file").write_text("x")
    assert_refused(
        run_cli(*TRIAL, "--out", str(tmp_path / "o"), "--record-frames", str(tmp_path / "file")), "not a folder"
    )


def test_the_frame_recorder_never_overwrites_a_frame(tmp_path):
    from bbw_sim.display.record import FrameRecorder
    from bbw_sim.display.snapshot import Snapshot

    rec = FrameRecorder(tmp_path / "f", lead_width_m=1.8)
    first = rec.add(Snapshot())
    assert first.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "f" / "frame_000002.png").write_bytes(b"someone else's")  # appears after the recorder started
    with pytest.raises(UserError, match="never overwritten"):
        rec.add(Snapshot())
    assert (tmp_path / "f" / "frame_000002.png").read_bytes() == b"someone else's"
    with pytest.raises(UserError, match="already holds frames"):
        FrameRecorder(tmp_path / "f", lead_width_m=1.8)


@pytest.mark.parametrize(
    "args, option",
    [
        (["plant", "--rig", "ci", "--seconds", "1", "--stats"], "--stats"),
        (["bench", "--rig", "ci", "--with-plant", "--seconds", "1", "--json"], "--json"),
    ],
)
def test_stats_and_json_files_are_never_overwritten(tmp_path, args, option):
    f = tmp_path / "figures.json"
    f.write_text("{}")
    assert_refused(run_cli(*args, str(f)), f"choose another {option}")
    assert f.read_text() == "{}"
