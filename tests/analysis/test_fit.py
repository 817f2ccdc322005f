"""``bbw-sim fit`` and ``bbw-sim surface``: least-squares identification of eq. 10 and eq. 8 pedal
feel with confidence intervals, the fitted feel rendered by the simulator, Fig. 5's surface.

The physics stated: known parameters are recovered from data made with the project's own pedal
feel model plus noise, inside their 95 % intervals, and those intervals cover the truth about 95 %
of the time and shrink as 1/sqrt(n); a trial's log recovers the feel the trial rendered; a feel
fitted to a log and pasted into pedal.yaml is what the next trial renders.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from bbw_sim.analysis.fit import MIN_RESIDUAL_DOF, PAD_CONTACT_FORCE_N, PRESSED_STROKE_M, fit_logs, load_points
from bbw_sim.analysis.surface import MAX_DRAWN_POINTS, drawn_indices
from bbw_sim.analysis.sysid import FitError, SingularFitError, fit_booster_feel, fit_linear_feel
from bbw_sim.cli import main
from bbw_sim.cli._common import pedal_feels as _pedal_feels
from bbw_sim.config import PedalConfig, default_path, init_lab_folder, load, load_config
from bbw_sim.errors import UserError
from bbw_sim.models.pedal_feel import LinearFeel, booster_force_array

RNG_SEED = 20050113
#: One fixed noise draw for the single-fit checks of eq. 10: each parameter of one draw misses its 95 %
#: interval 5 % of the time (RNG_SEED's draw puts C2 2.6 sigma off); the coverage test below shows
#: over 200 draws that the intervals are right, not this draw lucky.
ONE_DRAW_SEED = 1
NOISE_N = 2.0  # N, force-sensor noise (1 sigma) of the synthetic eq. 10 data
EQ8_NOISE_N = 0.5  # N, a good pedal force sensor, for the synthetic eq. 8 data
STROKE_RANGE_M = (0.002, 0.095)  # m, pressed and inside the 0.1 m feel domain
RATE_RANGE_M_S = (-0.5, 1.5)  # m/s, pedal applications of sec. 2.1's experiments
LINEAR_ROWS = 2000
EQ8_ROWS = 3000
COVERAGE_SEEDS = 200  # 400 intervals: the binomial 1-sigma of a 95 % coverage is 1.1 %
COVERAGE_RANGE = (0.91, 0.99)  # about 3.5 sigma either side of 0.95
FEW_ROWS, MANY_ROWS = 500, 8000  # 16x the rows: the interval 4x narrower
TRIAL_REL = 1e-6  # a trial's log is written with 9+ significant digits: its feel comes back to ~1e-7
TRIAL_EQ8_REL = 1e-5  # eq. 8 from a trial: the near-collinear C1 group comes back to a few 1e-7
R2_NEAR_ONE = 0.999
R2_EXACT = 1.0 - 1e-9
VIB_GAIN_N_S_M = 20.0  # N*s/m, the synthetic vibration overlay of the rig-log test
RIG_FEEL = (2500.0, 45.0)  # a "measured" pedal: C1 N/m, C2 N*s/m, unlike both packaged feels


def strokes(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(*STROKE_RANGE_M, n), rng.uniform(*RATE_RANGE_M_S, n)


def linear_data(c1: float, c2: float, n: int, seed: int, noise: float = NOISE_N):
    rng = np.random.default_rng(seed)
    x, xd = strokes(rng, n)
    feel = LinearFeel(c1, c2)
    f = np.array([feel.force(a, b) for a, b in zip(x, xd)]) + rng.normal(0.0, noise, n)
    return x, xd, f


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> Path:
    names = list(columns)
    rows = np.column_stack([np.asarray(columns[c], float) for c in names])
    path.write_text(",".join(names) + "\n" + "".join(",".join(f"{v!r}" for v in r) + "\n" for r in rows.tolist()))
    return path


def set_model_feel(config_dir: Path, feel: str, models=(1,)) -> None:
    p = config_dir / "models.yaml"
    data = yaml.safe_load(p.read_text())
    for m in models:
        data["models"][m]["feel"] = feel
    p.write_text(yaml.safe_dump(data, sort_keys=False))


def paste_feel(config_dir: Path, feel_yaml: Path) -> None:
    """What the FEEL.yaml header tells the experimenter: paste its lines under `feels:` as they are."""
    p = config_dir / "pedal.yaml"
    text = p.read_text()
    assert text.count("\nfeels:\n") == 1
    p.write_text(text.replace("\nfeels:\n", "\nfeels:\n" + feel_yaml.read_text(), 1))


def checker(config_dir=None):
    pedal, path, check = _pedal_feels(config_dir)
    return pedal, check


# --------------------------------------------------------------------------- synthetic recovery
def test_eq10_recovered_inside_its_intervals(cfg):
    c = cfg.pedal.feels["linear"]
    x, xd, f = linear_data(c.c1_n_per_m, c.c2_n_s_per_m, LINEAR_ROWS, ONE_DRAW_SEED)
    fit = fit_linear_feel(x, xd, f)
    lo, hi = fit.intervals()
    true = np.array([c.c1_n_per_m, c.c2_n_s_per_m])
    assert np.all((lo <= true) & (true <= hi)), (lo, fit.params, hi)
    assert fit.r_squared > R2_NEAR_ONE
    assert fit.rms_residual_n == pytest.approx(NOISE_N, rel=0.1)
    assert fit.dof == LINEAR_ROWS - 2
    # the intervals are those of OLS: s^2 (A^T A)^-1, t with n - 2 dof
    a = np.column_stack([x, xd])
    s2 = np.sum((f - a @ fit.params) ** 2) / (LINEAR_ROWS - 2)
    se = np.sqrt(np.diag(s2 * np.linalg.inv(a.T @ a)))
    assert fit.std_errors() == pytest.approx(se, rel=1e-9)


def test_eq10_intervals_cover_the_truth_95_percent_of_the_time():
    """Over many noise draws the 95 % intervals hold the true parameters ~95 % of the time: an interval
    too narrow (z for t, a missing s^2, sqrt(n) twice) or too wide fails this."""
    true = np.array(RIG_FEEL)
    inside = 0
    for seed in range(COVERAGE_SEEDS):
        fit = fit_linear_feel(*linear_data(*RIG_FEEL, n=30, seed=seed))  # few rows: t matters
        lo, hi = fit.intervals()
        inside += int(np.sum((lo <= true) & (true <= hi)))
    coverage = inside / (2 * COVERAGE_SEEDS)
    assert COVERAGE_RANGE[0] <= coverage <= COVERAGE_RANGE[1], coverage


def test_eq8_recovered_inside_its_intervals(cfg):
    c = cfg.pedal.feels["booster"]
    true = np.array([c.c1, c.c2, c.c3, c.c4, c.c5, c.c6, c.c7, c.c8, c.c9])
    rng = np.random.default_rng(RNG_SEED)
    x, xd = strokes(rng, EQ8_ROWS)
    f = booster_force_array(true, x, xd) + rng.normal(0.0, EQ8_NOISE_N, EQ8_ROWS)
    fit = fit_booster_feel(x, xd, f, c3=c.c3, domain=(0.0, cfg.pedal.max_stroke_m))
    lo, hi = fit.intervals()
    free = np.array(fit.free)
    assert not free[2] and fit.params[2] == c.c3 and fit.half_widths()[2] == 0.0  # C3 held
    assert np.all((lo[free] <= true[free]) & (true[free] <= hi[free])), list(zip(fit.names, lo, fit.params, hi))
    assert fit.r_squared > R2_NEAR_ONE
    assert fit.rms_residual_n == pytest.approx(EQ8_NOISE_N, rel=0.1)
    assert fit.dof == EQ8_ROWS - 8 and not fit.at_bound
    # the poles stay off the pedal's whole travel, not only off the data
    assert fit.params[1] > 0.0 and fit.params[4] / fit.params[2] > cfg.pedal.max_stroke_m


def test_interval_half_width_shrinks_as_one_over_sqrt_n():
    few = fit_linear_feel(*linear_data(*RIG_FEEL, n=FEW_ROWS, seed=1)).half_widths()
    many = fit_linear_feel(*linear_data(*RIG_FEEL, n=MANY_ROWS, seed=2)).half_widths()
    ratio = many / few
    assert np.all(ratio < 0.5), ratio
    assert ratio == pytest.approx(np.full(2, math.sqrt(FEW_ROWS / MANY_ROWS)), rel=0.15)


def test_singular_and_too_few():
    x = np.linspace(*STROKE_RANGE_M, 100)
    with pytest.raises(SingularFitError) as e:
        fit_linear_feel(x, np.zeros_like(x), 2000.0 * x)  # a held pedal: no damping information
    assert e.value.names == ("c2_n_s_per_m",)
    with pytest.raises(FitError):
        fit_linear_feel(x[:2], x[:2], x[:2])


# --------------------------------------------------------------------------- trials of the simulator
@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A lab config folder whose Model 1 renders the nominal linear feel (eq. 10)."""
    root = tmp_path_factory.mktemp("lab")
    init_lab_folder(root)
    set_model_feel(root / "config", "linear")
    return root / "config"


@pytest.fixture(scope="module")
def linear_trial(lab, tmp_path_factory):
    out = tmp_path_factory.mktemp("trials") / "m1-linear"
    assert (
        main(
            [
                "--config-dir",
                str(lab),
                "trial",
                "--model",
                "1",
                "--situation",
                "emergency-dry",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    return out


def test_a_trial_log_recovers_the_model1_feel(lab, linear_trial, tmp_path, capsys):
    cfg = load_config(lab)
    c = cfg.pedal.feels[cfg.models.models[1].feel]
    assert c.kind == "linear_eq10"
    pedal, check = checker(lab)
    r = fit_logs([linear_trial], "linear", max_stroke_m=pedal.max_stroke_m, check_feels=check)
    fit = r.feel.fit
    assert r.feel.points.force_column == "pedal_force_n"  # simulated time: the rendered feel's force
    assert fit.params == pytest.approx([c.c1_n_per_m, c.c2_n_s_per_m], rel=TRIAL_REL)
    assert fit.r_squared > R2_EXACT
    # only the pressed rows inside the feel's domain were fitted
    pts = r.feel.points
    assert pts.x.min() > PRESSED_STROKE_M and pts.x.max() <= pedal.max_stroke_m
    assert MIN_RESIDUAL_DOF < fit.rows < pts.rows_read
    # and through the command line, the file it writes holds the same feel
    out = tmp_path / "feel.yaml"
    assert main(["--config-dir", str(lab), "fit", str(linear_trial), "--feel", "linear", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "c1_n_per_m" in text and "R^2 1.000000" in text and "feels:" in text and "models.yaml" in text
    entry = yaml.safe_load(out.read_text())["measured"]
    assert entry["c1_n_per_m"] == pytest.approx(c.c1_n_per_m, rel=TRIAL_REL)


def test_a_trial_log_recovers_the_packaged_booster_feel(cfg, tmp_path):
    """Model 1 of the packaged config renders eq. 8: fitting eq. 8 to its log gives the configured C1..C9."""
    out = tmp_path / "m1"
    assert main(["trial", "--model", "1", "--situation", "emergency-dry", "--out", str(out), "--quiet"]) == 0
    c = cfg.pedal.feels[cfg.models.models[1].feel]
    assert c.kind == "booster_eq8"
    pedal, check = checker()
    fit = fit_logs([out], "booster", max_stroke_m=pedal.max_stroke_m, check_feels=check).feel.fit
    assert fit.params == pytest.approx([c.c1, c.c2, c.c3, c.c4, c.c5, c.c6, c.c7, c.c8, c.c9], rel=TRIAL_EQ8_REL)
    assert fit.r_squared > R2_EXACT


def test_a_fitted_feel_loads_through_the_pedal_schema_and_is_rendered(tmp_path):
    """A pedal "measured on the rig" (a CSV of eq. 10 with other parameters, plus noise) is fitted, its
    FEEL.yaml pasted as it is under pedal.yaml's feels:, named by Model 1; the next trial renders it."""
    x, xd, f = linear_data(*RIG_FEEL, n=LINEAR_ROWS, seed=RNG_SEED)
    csv = write_csv(tmp_path / "rig-pedal.csv", {"pedal_stroke_m": x, "pedal_velocity_m_s": xd, "pedal_force_n": f})
    feel_yaml = tmp_path / "rig-pedal.yaml"
    assert main(["fit", str(csv), "--feel", "linear", "--out", str(feel_yaml), "--name", "rig_pedal"]) == 0
    root = tmp_path / "lab"
    init_lab_folder(root)
    paste_feel(root / "config", feel_yaml)
    set_model_feel(root / "config", "rig_pedal", models=(1, 2, 3, 4, 5))
    pedal = load(PedalConfig, root / "config" / "pedal.yaml")  # the project's pedal schema accepts it
    got = pedal.feels["rig_pedal"]
    assert got.kind == "linear_eq10"
    assert (got.c1_n_per_m, got.c2_n_s_per_m) == pytest.approx(RIG_FEEL, rel=0.01)
    assert {"booster", "linear"} <= set(pedal.feels)  # pasted beside the packaged feels
    trial = tmp_path / "t"
    assert (
        main(
            [
                "--config-dir",
                str(root / "config"),
                "trial",
                "--model",
                "3",
                "--situation",
                "emergency-dry",
                "--out",
                str(trial),
                "--quiet",
            ]
        )
        == 0
    )
    p2, check = checker(root / "config")
    again = fit_logs([trial], "linear", max_stroke_m=p2.max_stroke_m, check_feels=check).feel.fit
    assert again.params == pytest.approx([got.c1_n_per_m, got.c2_n_s_per_m], rel=TRIAL_REL)


# --------------------------------------------------------------------------- which force, which rows
END_STOP_M = 0.103  # m, beyond the packaged 0.1 m full stroke
SOFTENED = 0.5  # -, Model 3's stiffness_scale on ABS
WRONG_FORCE_N = 900.0  # N, what the left-out rows of the rig-log test carry
COMMANDED_SHARE = 0.5  # -, the rig-log test's commanded force is this share of the pad force
FOOT_ON_STROKE_M = (0.02, 0.095)  # m, and
FOOT_ON_RATE_M_S = (-0.3, 1.5)  # m/s: where the rig-log test's feel pushes the foot with 36 N or more


def test_rig_logs_fit_the_pad_force_and_only_rows_that_show_the_feel(tmp_path):
    """A real-time rig log (wall_s finite): auto fits pad_force_n; rows at rest, beyond full stroke, softened,
    with torque off or with the foot off the pad carry a wrong force and must be left out; the vibration
    overlay is subtracted."""
    rng = np.random.default_rng(ONE_DRAW_SEED)
    n = LINEAR_ROWS
    x, xd = rng.uniform(*FOOT_ON_STROKE_M, n), rng.uniform(*FOOT_ON_RATE_M_S, n)  # the foot pushes: F > 30 N
    feel = RIG_FEEL[0] * x + RIG_FEEL[1] * xd
    assert feel.min() > PAD_CONTACT_FORCE_N + 10 * NOISE_N
    vib = VIB_GAIN_N_S_M * xd  # an overlay that would pass for damping if it were not subtracted
    pad = feel + vib + rng.normal(0.0, NOISE_N, n)
    cols = {
        "t_s": np.arange(n) * 1e-3,
        "pedal_stroke_m": x,
        "pedal_velocity_m_s": xd,
        "pedal_force_n": COMMANDED_SHARE * feel,
        "stiffness_scale": np.ones(n),
        "vibration_n": vib,
        "pad_force_n": pad,
        "wall_s": np.arange(n) * 1e-3,
        "enabled": np.ones(n),
    }
    bad = np.arange(0, n, 10)
    kinds = np.arange(bad.size) % 5
    cols["pedal_stroke_m"] = x.copy()
    cols["pedal_stroke_m"][bad[kinds == 0]] = 0.0  # at rest
    cols["pedal_stroke_m"][bad[kinds == 1]] = END_STOP_M  # on the end stop
    cols["stiffness_scale"][bad[kinds == 2]] = SOFTENED  # Model 3 softened
    cols["enabled"][bad[kinds == 3]] = 0.0  # torque off
    cols["pad_force_n"][bad[kinds == 4]] = 0.0  # foot off the pad
    cols["pad_force_n"][bad[kinds < 4]] = WRONG_FORCE_N  # nothing about these rows is the feel
    csv = write_csv(tmp_path / "rig.csv", cols)
    pedal, check = checker()
    r = fit_logs([csv], "linear", max_stroke_m=pedal.max_stroke_m, check_feels=check)
    assert r.feel.points.force_column == "pad_force_n"
    assert r.feel.fit.rows == n - bad.size
    lo, hi = r.feel.fit.intervals()
    assert np.all((lo <= RIG_FEEL) & (np.array(RIG_FEEL) <= hi)), (lo, hi)
    # by hand: the commanded force of the same log is half the feel
    r2 = fit_logs([csv], "linear", force="pedal", max_stroke_m=pedal.max_stroke_m, check_feels=check)
    assert r2.feel.points.force_column == "pedal_force_n"
    assert r2.feel.fit.params == pytest.approx(COMMANDED_SHARE * np.array(RIG_FEEL) - [0.0, VIB_GAIN_N_S_M], rel=1e-9)
    # a simulated log (wall_s nan) fits pedal_force_n by default
    cols["wall_s"] = np.full(n, np.nan)
    sim = write_csv(tmp_path / "sim.csv", cols)
    assert load_points([sim], max_stroke_m=pedal.max_stroke_m).force_column == "pedal_force_n"


def test_a_torn_last_row_is_dropped_and_said(linear_trial, tmp_path, capsys):
    text = (linear_trial / "trial.csv").read_text()
    torn = tmp_path / "torn.csv"
    torn.write_text(text[: int(len(text) * 0.97)])  # cut mid-row, as a crash would
    assert main(["fit", str(torn), "--feel", "linear"]) == 0
    assert "last row is incomplete" in capsys.readouterr().err


# --------------------------------------------------------------------------- errors a user can cause
def _errors(tmp_path: Path, linear_trial: Path):
    (tmp_path / "empty").mkdir()
    write_csv(tmp_path / "nocol.csv", {"pedal_stroke_m": [0.01, 0.02], "pedal_force_n": [20.0, 40.0]})
    (tmp_path / "corrupt.csv").write_text("pedal_stroke_m,pedal_velocity_m_s,pedal_force_n\n0.01,0.1,26\n0.02,x,46\n")
    (tmp_path / "truncated.csv").write_text("pedal_stroke_m,pedal_veloc")
    write_csv(
        tmp_path / "few.csv",
        {
            "pedal_stroke_m": [0.01, 0.02, 0.03],
            "pedal_velocity_m_s": [0.1, 0.2, 0.1],
            "pedal_force_n": [26.0, 52.0, 66.0],
        },
    )
    xs = np.linspace(*STROKE_RANGE_M, 100)
    write_csv(tmp_path / "held.csv", {"pedal_stroke_m": xs, "pedal_velocity_m_s": 0 * xs, "pedal_force_n": 2e3 * xs})
    (tmp_path / "exists.yaml").write_text("x: 1\n")
    (tmp_path / "exists.png").write_bytes(b"")
    t = str(tmp_path)
    return [
        (["fit", f"{t}/nothere", "--feel", "linear"], "nothere: no such file"),
        (["fit", f"{t}/empty", "--feel", "linear"], "empty: no trial.csv"),
        (["fit", f"{t}/nocol.csv", "--feel", "linear"], "nocol.csv: no column 'pedal_velocity_m_s'"),
        (["fit", f"{t}/corrupt.csv", "--feel", "linear"], "corrupt.csv line 3"),
        (["fit", f"{t}/truncated.csv", "--feel", "linear"], "truncated.csv has no complete header"),
        (["fit", f"{t}/few.csv", "--feel", "linear"], "few.csv: only 3 rows"),
        (["fit", f"{t}/few.csv", "--feel", "booster"], "few.csv: only 3 rows"),
        (["fit", f"{t}/held.csv", "--feel", "linear"], "held.csv: singular fit"),
        (["fit", str(linear_trial), "--feel", "linear", "--out", f"{t}/exists.yaml"], "exists.yaml already exists"),
        (["fit", str(linear_trial), "--feel", "linear", "--name", "two words"], "bad --name"),
        (["surface", "pedal:nosuch", "--out", f"{t}/s.png"], "unknown feel 'nosuch'"),
        (["surface", f"{t}/nofeel.yaml", "--out", f"{t}/s.png"], "nofeel.yaml: no such feel file"),
        (["surface", "pedal:booster", "--out", f"{t}/exists.png"], "exists.png already exists"),
        (["surface", str(linear_trial), "--out", f"{t}/s.png"], "--feel linear|booster"),
        (["surface", f"{t}/nocol.csv", "--feel", "linear", "--out", f"{t}/s.png"], "nocol.csv: no column"),
        (["surface", f"{t}/exists.yaml", "--out", f"{t}/s.png"], "exists.yaml"),
        (["surface", str(default_path("config", "pedal.yaml")), "--out", f"{t}/s.png"], "is a whole pedal.yaml"),
        (["surface", "pedal:booster", str(linear_trial), "--feel", "linear", "--out", f"{t}/s.png"], "give one of"),
    ]


def test_user_errors_are_one_line_and_exit_2(tmp_path, linear_trial, capsys):
    for argv, expect in _errors(tmp_path, linear_trial):
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("bbw-sim: error: "), (argv, err)
        assert expect in err, (argv, err)
    assert not (tmp_path / "s.png").exists()


def test_a_fit_the_schema_refuses_is_not_written(tmp_path, capsys):
    """Negative damping (a motor pushing the foot along) is no feel pedal.yaml accepts: exit 2, no file."""
    x, xd, f = linear_data(2000.0, -10.0, n=LINEAR_ROWS, seed=3, noise=0.1)
    csv = write_csv(tmp_path / "neg.csv", {"pedal_stroke_m": x, "pedal_velocity_m_s": xd, "pedal_force_n": f})
    out = tmp_path / "neg.yaml"
    assert main(["fit", str(csv), "--feel", "linear", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "c2_n_s_per_m" in err and "nothing written" in err and err.count("\n") == 1
    assert not out.exists()


def test_the_command_line_exits_2(tmp_path):
    """The real process: exit status 2, one line on stderr."""
    import subprocess
    import sys

    p = subprocess.run(
        [sys.executable, "-m", "bbw_sim.cli", "fit", str(tmp_path / "missing"), "--feel", "linear"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "missing: no such file" in p.stderr


# --------------------------------------------------------------------------- the impedance surface (Fig. 5)
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
PRESS_ROWS = 300  # rows of the quick press in the subsampling test
BUDGET_USED = 0.9  # -, the subsample uses at least this fraction of its budget


def test_surface_of_a_named_feel_and_of_a_fit_with_its_points(tmp_path, linear_trial, capsys):
    named = tmp_path / "booster.png"
    assert main(["surface", "pedal:booster", "--out", str(named)]) == 0
    assert named.read_bytes()[:8] == PNG_MAGIC
    fitted = tmp_path / "fit.png"
    assert main(["surface", str(linear_trial), "--feel", "linear", "--out", str(fitted)]) == 0
    out = capsys.readouterr().out
    assert fitted.read_bytes()[:8] == PNG_MAGIC
    assert "c1_n_per_m" in out  # fitted first
    drawn, total = map(int, re.search(r"with (\d+) of (\d+) measured points", out).groups())
    assert drawn <= MAX_DRAWN_POINTS < total  # the points subsampled for drawing
    # a FEEL.yaml written by fit, with a log's points on it
    feel = tmp_path / "f.yaml"
    assert main(["fit", str(linear_trial), "--feel", "linear", "--out", str(feel)]) == 0
    both = tmp_path / "both.png"
    assert main(["surface", str(feel), str(linear_trial), "--out", str(both)]) == 0
    assert both.read_bytes()[:8] == PNG_MAGIC
    assert "R^2 1.000000" in capsys.readouterr().out


def test_drawn_points_are_a_bounded_spread_subsample():
    """A minute of 1 kHz log: a 0.3 s press to 80 mm, then a hold with 10 um of stroke-sensor noise."""
    rng = np.random.default_rng(RNG_SEED)
    n, hold_m, noise_m, dt_s = 60_000, 0.08, 1e-5, 1e-3
    x = np.concatenate(
        [
            np.linspace(0.0, hold_m, PRESS_ROWS),
            np.full(n - PRESS_ROWS, hold_m) + rng.normal(0.0, noise_m, n - PRESS_ROWS),
        ]
    )
    xd = np.gradient(x, dt_s)
    f = RIG_FEEL[0] * x + RIG_FEEL[1] * xd
    idx = drawn_indices(x, xd, f)
    assert BUDGET_USED * MAX_DRAWN_POINTS <= idx.size <= MAX_DRAWN_POINTS
    assert np.all(np.diff(idx) > 0) and idx[-1] < n
    # the quick press (0.5 % of the rows) is drawn whole, not as 0.5 % of the points
    assert np.sum(idx < PRESS_ROWS) == PRESS_ROWS
    assert np.array_equal(drawn_indices(x[:50], xd[:50], f[:50]), np.arange(50))


def test_fit_refuses_a_non_feel_out_and_never_overwrites(tmp_path, linear_trial):
    pedal, check = checker()
    with pytest.raises(UserError, match="ends in .yaml"):
        fit_logs([linear_trial], "linear", out=tmp_path / "f.txt", max_stroke_m=pedal.max_stroke_m, check_feels=check)
    out = tmp_path / "f.yaml"
    fit_logs([linear_trial], "linear", out=out, max_stroke_m=pedal.max_stroke_m, check_feels=check)
    before = out.read_bytes()
    with pytest.raises(UserError, match="already exists"):
        fit_logs([linear_trial], "linear", out=out, max_stroke_m=pedal.max_stroke_m, check_feels=check)
    assert out.read_bytes() == before
