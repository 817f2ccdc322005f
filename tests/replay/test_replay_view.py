"""``bbw-sim replay --display / --record-frames``: a logged trial drawn again as its subject saw it.

A simulated-time trial is run once with ``--record-frames`` (the frames its display hook drew);
the replay of its log must give as many frames as the trial's length and display rate imply, and
each frame pixel for pixel the one the trial drew: in simulated time the snapshot of tick k is
taken before the tick, which is what row k of the log holds, and the log's 9 significant digits
are far finer than a pixel.  (The real-time side, where the snapshot is row k + 1, is checked
against the VisualCue frames of a live trial in test_replay_can.py.)
"""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pygame
import pytest

from bbw_sim.config import load_config
from bbw_sim.config.display import load_display_config
from bbw_sim.display.snapshot import Phase
from bbw_sim.errors import UserError
from bbw_sim.io.triallog import read_rows
from bbw_sim.replay.view import load_frames, refuse_frames_folder, show
from bbw_sim.timebase.simulated import run_logged_trial
from bbw_sim.trial import TrialSpec

SPEC = TrialSpec(2, "emergency-dry", 0)  # about 12 s: the lead car brakes, ABS cycles, the car stops
FAST = 25.0  # -, playback speed of the dummy display test
WITH_RECORDING = 10.0  # -, playback speed of the display-and-record test
START_MARGIN_S = 0.05  # s: the first frame is published at once, so the replay may be this much under span / speed
ESTOP_AT_S = 5.0  # s of trial, an E-stop injected into a copy of the log
ESTOP_WINDOW_S = 0.5  # s of log kept on either side of it
PART_S = (8.0, 10.0)  # s of trial: the part of the log the display-and-record test plays (braking, ABS)


@pytest.fixture(scope="module")
def trial(tmp_path_factory):
    """(trial folder, the frames the trial itself recorded) of one simulated-time trial."""
    base = tmp_path_factory.mktemp("replay_view")
    out, frames = base / "trial", base / "trial_frames"
    run_logged_trial(load_config(), SPEC, out, record_frames=frames)
    return out, frames


def _pixels(path: Path) -> bytes:
    return pygame.image.tostring(pygame.image.load(str(path)), "RGB")


def _pngs(folder: Path) -> list[Path]:
    return sorted(folder.glob("frame_*.png"))


def _expected_frames(folder: Path) -> int:
    """One frame per display tick: ticks k = 0, e, 2e, ... below the trial's row count, e = control / display rate."""
    cfg = load_config()
    every = int(round(cfg.timing.control_rate_hz / cfg.timing.display_rate_hz))
    n_rows = len(read_rows(folder / "trial.csv")["t_s"])
    return (n_rows - 1) // every + 1


def test_recorded_frames_are_the_trials_own_pixel_for_pixel(trial, tmp_path):
    folder, original = trial
    out = tmp_path / "frames"
    r = show(folder, None, out, 1.0, quiet=True)
    got, want = _pngs(out), _pngs(original)
    n = _expected_frames(folder)
    duration = read_rows(folder / "trial.csv")["t_s"][-1]
    assert abs(n - duration * load_config().timing.display_rate_hz) <= 1, "frames = trial length x display rate"
    assert r.frames == r.total == r.recorded == len(got) == n == len(want)
    assert [p.name for p in got] == [p.name for p in want]
    differ = [p.name for p, q in zip(got, want) if _pixels(p) != _pixels(q)]
    assert not differ, f"{len(differ)} of {n} frames differ from the trial's recording, first {differ[:3]}"
    assert r.driver is None and r.stopped is None


def test_the_frames_are_drawn_from_the_logged_rows(trial):
    folder, _ = trial
    f = load_frames(folder)
    d = read_rows(folder / "trial.csv")
    assert f.mode == "simulated-time" and f.every == 50 and f.dt_s == 0.001
    idx = np.arange(0, len(d["t_s"]), f.every)
    assert f.rows == idx.tolist()  # simulated time: row k itself
    assert [s.t_s for s in f.snapshots] == d["t_s"][idx].tolist()
    assert [s.gap_m for s in f.snapshots] == d["gap_m"][idx].tolist()
    assert [s.speed_m_s for s in f.snapshots] == d["speed_m_s"][idx].tolist()
    assert {s.phase for s in f.snapshots} >= {Phase.FOLLOWING, Phase.BRAKING, Phase.STOPPED}
    assert any(s.abs_active for s in f.snapshots) and not any(s.estop for s in f.snapshots)


def _copy_with_events(folder: Path, dest: Path, edit) -> Path:
    shutil.copytree(folder, dest)
    lines = [json.loads(x) for x in (dest / "trial.jsonl").read_text().splitlines()]
    (dest / "trial.jsonl").write_text("".join(json.dumps(e) + "\n" for e in edit(lines)))
    return dest


def test_a_real_time_log_shows_the_row_after_the_tick(trial, tmp_path):
    """The live loop publishes after SimCore.tick has stepped the world to t + dt: row k + 1."""
    folder, _ = trial
    live = _copy_with_events(folder, tmp_path / "live", lambda ev: [ev[0] | {"mode": "real-time"}] + ev[1:])
    f = load_frames(live)
    d = read_rows(live / "trial.csv")
    n = len(d["t_s"])
    ticks = np.arange(0, n, f.every)
    src = np.where(ticks + 1 < n, ticks + 1, ticks)
    assert f.rows == src.tolist()
    assert [s.t_s for s in f.snapshots] == d["t_s"][ticks].tolist()  # the tick's own time
    assert [s.lead_visual_angle_rad for s in f.snapshots] == d["visual_angle_rad"][src].tolist()


def _keep_rows(folder: Path, t_from_s: float, t_to_s: float) -> None:
    """Cut a copied log down to the rows from t_from_s to before t_to_s (a shorter test)."""
    csv = folder / "trial.csv"
    header, *rows = csv.read_text().splitlines()
    keep = [r for r in rows if t_from_s <= float(r.split(",", 1)[0]) < t_to_s]
    csv.write_text("\n".join([header, *keep]) + "\n")


def test_an_estop_is_shown_from_its_fault_event_on(trial, tmp_path):
    folder, _ = trial

    def add_estop(ev):
        fault = {"event": "fault", "t_s": ESTOP_AT_S, "reason": "estop", "detail": None}
        return ev[:-1] + [fault] + ev[-1:]

    copy = _copy_with_events(folder, tmp_path / "estop", add_estop)
    _keep_rows(copy, ESTOP_AT_S - ESTOP_WINDOW_S, ESTOP_AT_S + ESTOP_WINDOW_S)
    f = load_frames(copy)
    assert [s.estop for s in f.snapshots] == [s.t_s >= ESTOP_AT_S for s in f.snapshots]
    assert 0 < sum(s.estop for s in f.snapshots) < len(f.snapshots)
    out = tmp_path / "frames"
    show(copy, None, out, 1.0, quiet=True)
    colour = tuple(load_display_config().colours.estop)
    corner = [tuple(pygame.image.load(str(p)).get_at((0, 0)))[:3] for p in _pngs(out)]
    assert corner == [colour if s.estop else corner[0] for s in f.snapshots]
    assert corner[0] != colour


def test_the_dummy_display_plays_to_the_end_at_high_speed(trial):
    folder, _ = trial
    f = load_frames(folder)
    t0 = time.monotonic()
    r = show(folder, "dummy", None, FAST, quiet=True)
    wall = time.monotonic() - t0
    assert r.stopped is None and r.frames == r.total == len(f.snapshots)
    assert r.driver == "dummy" and r.drawn > 0 and r.recorded == 0
    # paced: never faster than speed allows (no upper bound: a busy machine is slow, not fast)
    assert r.wall_s >= f.span_s / FAST - START_MARGIN_S, f"{r.wall_s:.3f} s for {f.span_s:.2f} s at {FAST}x"
    assert wall >= r.wall_s


def test_display_and_recording_together(trial, tmp_path):
    folder, original = trial
    part = tmp_path / "part"
    shutil.copytree(folder, part)
    _keep_rows(part, *PART_S)
    f = load_frames(part)
    out = tmp_path / "frames"
    r = show(part, "dummy", out, WITH_RECORDING, quiet=True)
    got = _pngs(out)
    assert r.stopped is None and r.recorded == r.frames == r.total == len(got) == len(f.snapshots)
    assert r.drawn > 0 and r.wall_s >= f.span_s / WITH_RECORDING - START_MARGIN_S
    # the trial's own frame of the same tick: frame_{k / every + 1}
    first = int(round(f.snapshots[0].t_s / f.frame_interval_s))
    want = _pngs(original)[first : first + len(got)]
    differ = [p.name for p, q in zip(got, want) if _pixels(p) != _pixels(q)]
    assert not differ, f"{len(differ)} of {len(got)} frames differ from the trial's recording"


def test_a_non_empty_frames_folder_is_refused_before_anything_runs(trial, tmp_path):
    folder, _ = trial
    out = tmp_path / "frames"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(UserError, match="not empty") as e:
        show(folder, None, out, 1.0, quiet=True)
    assert str(out) in str(e.value) and sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    f = tmp_path / "a-file"
    f.write_text("x")
    with pytest.raises(UserError, match="not a folder"):
        refuse_frames_folder(f)
    refuse_frames_folder(tmp_path / "new")  # new: fine
    (tmp_path / "empty").mkdir()
    refuse_frames_folder(tmp_path / "empty")  # empty: fine


def test_nothing_to_show_and_bad_arguments_are_one_line(trial, tmp_path):
    folder, _ = trial
    for args, match in [
        ((folder, None, None, 1.0), "nothing to show"),
        ((folder, "off", None, 1.0), "nothing to show"),
        ((folder, "projector", None, 1.0), "--display"),
        ((folder, None, tmp_path / "f", 0.0), "--speed"),
        ((folder, None, tmp_path / "f", math.nan), "--speed"),
        ((folder, None, tmp_path / "f", -2.0), "--speed"),
        ((tmp_path / "nowhere", None, tmp_path / "f", 1.0), "trial.csv: missing"),
    ]:
        with pytest.raises(UserError, match=match) as e:
            show(*args, quiet=True)
        assert "\n" not in str(e.value)
    assert not (tmp_path / "f").exists()


def test_a_log_without_a_display_column_names_the_file_and_column(trial, tmp_path):
    folder, _ = trial
    copy = tmp_path / "cut"
    shutil.copytree(folder, copy)
    csv = copy / "trial.csv"
    header, rest = csv.read_text().split("\n", 1)
    csv.write_text(header.replace("gap_m", "gap_feet") + "\n" + rest)
    with pytest.raises(UserError, match="no column gap_m") as e:
        load_frames(copy)
    assert str(csv) in str(e.value)


def test_a_corrupt_phase_names_the_line(trial, tmp_path):
    folder, _ = trial
    copy = tmp_path / "bad"
    shutil.copytree(folder, copy)
    csv = copy / "trial.csv"
    lines = csv.read_text().split("\n")
    col = lines[0].split(",").index("phase")
    cells = lines[1].split(",")
    cells[col] = "99"
    lines[1] = ",".join(cells)
    csv.write_text("\n".join(lines))
    with pytest.raises(UserError, match=r"line 2: phase = 99"):
        load_frames(copy)


def test_an_older_log_without_its_config_takes_the_rates_from_cfg(trial, tmp_path):
    """bbw-sim 0.3 logs hold no config_resolved: the display rate and the lead car's width come from cfg."""
    folder, _ = trial
    old = _copy_with_events(
        folder, tmp_path / "old", lambda ev: [{k: v for k, v in ev[0].items() if k != "config_resolved"}] + ev[1:]
    )
    cfg = load_config()
    f = load_frames(old, cfg)
    assert f.display_rate_hz == cfg.timing.display_rate_hz and f.lead_width_m == cfg.vehicle.lead_car.width_m
    assert len(f.notes) == 1 and "no logged config" in f.notes[0]
    assert [s.gap_m for s in f.snapshots] == [s.gap_m for s in load_frames(folder).snapshots]
