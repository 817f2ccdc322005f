"""A whole trial: the log contract, determinism, outcomes, and the command line."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bbw_sim.cli import main
from bbw_sim.io.events import read_events
from bbw_sim.io.triallog import read_rows
from bbw_sim.timebase.simulated import run_trial
from bbw_sim.trial import COLUMNS, TrialSpec

REPO = Path(__file__).resolve().parents[2]
REQUIRED = (
    "t_s",
    "pedal_stroke_m",
    "pedal_velocity_m_s",
    "pedal_force_n",
    "motor_torque_nm",
    "wheel_speed_rad_s",
    "speed_m_s",
    "slip",
    "brake_pressure_pa",
    "abs_active",
    "gap_m",
    "lead_speed_m_s",
)


def run_cli(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "bbw_sim.cli", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={**os.environ, **(env or {})},
        timeout=120,
    )


@pytest.fixture(scope="module")
def trial_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("trial") / "m2-ed"
    assert (
        main(["trial", "--model", "2", "--situation", "emergency-dry", "--seed", "7", "--out", str(out), "--quiet"])
        == 0
    )
    return out


def test_log_contract(trial_dir, cfg):
    d = read_rows(trial_dir / "trial.csv")
    header = (trial_dir / "trial.csv").read_text().splitlines()[0].split(",")
    assert tuple(header) == COLUMNS
    assert set(REQUIRED) <= set(header)
    t = d["t_s"]
    assert t[0] == 0.0 and np.allclose(np.diff(t), cfg.dt)
    ev = read_events(trial_dir / "trial.jsonl")
    assert ev[0]["event"] == "trial" and ev[-1]["event"] == "end"
    meta = ev[0]
    for k in ("model", "situation", "road", "seed", "lead_brake_time_s", "abs"):
        assert k in meta
    assert meta["model"] == 2 and meta["seed"] == 7 and meta["road"] == "dry" and meta["abs"] is True
    names = [e["event"] for e in ev]
    assert "lead_brake" in names and "abs_on" in names
    end = ev[-1]
    # the log and the events agree
    assert end["abs_cycles"] >= 1
    assert d["pedal_stroke_m"].max() == pytest.approx(end["peak_stroke_m"], rel=1e-6)
    lead = next(e for e in ev if e["event"] == "lead_brake")
    i = np.searchsorted(t, lead["t_s"])
    assert d["lead_speed_m_s"][i - 1] == pytest.approx(d["lead_speed_m_s"][0])
    assert d["lead_speed_m_s"][i + 100] < d["lead_speed_m_s"][0]
    if end["outcome"] == "stopped":
        stop = next(e for e in ev if e["event"] == "stop")
        j = np.searchsorted(t, stop["t_s"])
        assert d["gap_m"][j] == pytest.approx(stop["gap_m"], abs=0.05)
        assert d["speed_m_s"][j] < cfg.vehicle.stop_speed_m_s
    # the ABS flag in the log matches abs_on / abs_off events
    on = d["abs_active"] > 0
    starts = np.count_nonzero(on[1:] & ~on[:-1])
    assert starts == names.count("abs_on")
    # the rendered force column is the feel's force (torque = F * lever arm where not limited)
    lim = np.abs(d["motor_torque_nm"]) < cfg.controller.max_torque_nm - 1
    ratio = d["motor_torque_nm"][lim][200:] / d["pedal_force_n"][lim][200:]
    assert np.median(ratio) == pytest.approx(cfg.controller.lever_arm_m, rel=1e-3)


def test_same_seed_same_bytes_other_seed_other_trial(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for out, seed in ((a, 3), (b, 3), (c, 4)):
        assert (
            main(
                [
                    "trial",
                    "--model",
                    "3",
                    "--situation",
                    "gentle-wet",
                    "--seed",
                    str(seed),
                    "--out",
                    str(out),
                    "--quiet",
                ]
            )
            == 0
        )
    assert (a / "trial.csv").read_bytes() == (b / "trial.csv").read_bytes()
    assert (a / "trial.jsonl").read_bytes() == (b / "trial.jsonl").read_bytes()
    assert (a / "trial.csv").read_bytes() != (c / "trial.csv").read_bytes()
    ta = read_events(a / "trial.jsonl")[0]["lead_brake_time_s"]
    tc = read_events(c / "trial.jsonl")[0]["lead_brake_time_s"]
    lo, hi = 3.0, 8.0
    assert lo <= ta <= hi and lo <= tc <= hi and ta != tc


@pytest.mark.parametrize("model", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("situation", ["gentle-dry", "gentle-wet", "emergency-dry", "emergency-wet"])
def test_every_model_and_situation_ends_in_a_classified_outcome(cfg, model, situation):
    r = run_trial(cfg, TrialSpec(model, situation, 11))
    s = r.summary
    assert s["outcome"] in ("stopped", "collision")
    if s["outcome"] == "stopped":
        assert 0.0 < s["stop_gap_m"] < cfg.scenario.headway_s * cfg.scenario.initial_speed_m_s
    else:
        assert s["collision_speed_m_s"] > 0
    assert (s["abs_cycles"] == 0) if model == 1 else True
    assert 0 < s["peak_stroke_m"] < cfg.pedal.max_stroke_m + 0.005


def test_model1_emergency_wet_locks_while_abs_keeps_steering_grip(cfg):
    """Model 1 in an emergency on a wet road locks the wheel (slip 1); Model 2 never keeps it there."""
    rows1, rows2 = [], []
    run_trial(cfg, TrialSpec(1, "emergency-wet", 5), on_row=rows1.append)
    run_trial(cfg, TrialSpec(2, "emergency-wet", 5), on_row=rows2.append)
    i_slip, i_v = COLUMNS.index("slip"), COLUMNS.index("speed_m_s")
    slip1 = np.array([r[i_slip] for r in rows1 if r[i_v] > 2.0])
    slip2 = np.array([r[i_slip] for r in rows2 if r[i_v] > 2.0])
    assert slip1.max() == pytest.approx(1.0)
    assert np.mean(slip2 > 0.5) < 0.02


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--model", "9", "--situation", "gentle-dry"], "unknown model 9"),
        (["--model", "two", "--situation", "gentle-dry"], "unknown model 'two'"),
        (["--model", "1", "--situation", "rainy"], "unknown situation 'rainy'"),
        (["--model", "1", "--situation", "gentle-dry", "--seed", "-1"], "bad seed"),
        (["--model", "1", "--situation", "gentle-dry", "--seed", "1.5"], "bad seed"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path, args, needle):
    p = run_cli("trial", *args, "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert needle in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert "Traceback" not in p.stderr


def test_unwritable_out_is_one_line_exit_2(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    p = run_cli("trial", "--model", "1", "--situation", "gentle-dry", "--out", str(blocker / "sub"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert "cannot create output folder" in p.stderr


def test_existing_log_is_never_overwritten(trial_dir):
    before = (trial_dir / "trial.csv").read_bytes()
    p = run_cli("trial", "--model", "1", "--situation", "gentle-dry", "--out", str(trial_dir))
    assert p.returncode == 2 and "never overwritten" in p.stderr
    assert (trial_dir / "trial.csv").read_bytes() == before


def test_trial_prints_outcome(tmp_path):
    p = run_cli("trial", "--model", "1", "--situation", "emergency-dry", "--seed", "2", "--out", str(tmp_path / "o"))
    assert p.returncode == 0, p.stderr
    assert "ABS cycles 0" in p.stdout and "peak stroke" in p.stdout
    assert ("stopped" in p.stdout) or ("COLLISION" in p.stdout)


def test_plot_a_logged_trial_and_refuse_a_corrupt_one(trial_dir, tmp_path):
    png = tmp_path / "t.png"
    p = run_cli("plot", str(trial_dir), "--png", str(png))
    assert p.returncode == 0, p.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "trial.csv").write_text("t_s,pedal_stroke_m\n0,abc\n1,2\n")
    (bad / "trial.jsonl").write_text('{"event": "trial"\n')
    p = run_cli("plot", str(bad))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr
    assert "corrupt" in p.stderr
    p = run_cli("plot", str(tmp_path / "nothing-here"))
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1
