"""``bbw-sim replay PATH --display window|dummy`` / ``--record-frames DIR``: a logged trial, as the subject saw it.

The subject's screen is drawn from a :class:`~bbw_sim.display.snapshot.Snapshot` the loop
publishes every ``display_every`` ticks (timing.yaml: control rate / display rate).  Every
field of that snapshot is in the trial's log, so the screen can be drawn again, frame by frame:

* ``trial.csv``: ``t_s``, ``gap_m``, ``visual_angle_rad``, ``speed_m_s``, ``phase`` and
  ``abs_active`` (read by column name: the log may grow columns);
* ``trial.jsonl``: the ``trial`` event's ``dt_s`` (the row spacing), its logged config
  (``config_resolved``: the display rate and the lead car's width the trial ran with), and the
  ``fault`` events: the E-stop is shown from the first ``fault`` with reason ``estop`` on (the
  link latches it for the rest of the trial).

One snapshot per display frame: the rows at the ticks k = 0, e, 2e, ... (e = ticks per display
frame).  Which row holds what the subject saw at tick k depends on where the snapshot was taken:

* simulated time (``run/simulated.py``) takes it *before* the tick: the world at t_k, which is
  row k.  Replayed frames are then pixel-for-pixel those of ``bbw-sim trial --record-frames``
  (the log writes 9 significant digits; a value that close to a pixel boundary could in
  principle move one pixel, which the test would show);
* real time (``run/live/driver.py``) takes it *after* the tick has stepped the world to
  t_k + dt, which is row k + 1 (its ``t_s`` is still t_k).  The last frame of a trial that ended
  on a display tick has no row k + 1 and uses row k (1 ms older than what was shown).

What a replay cannot show: the display's own "E-stop requested" banner between the key press and
the loop's acknowledgement (at most one tick), the PAUSED screen of a paused live trial (the
trial clock stood still, so the log has no rows for it; the replay goes on at the resumed
tick), and the live display's own frame timing (its recording, ``trial --rig ... --record-frames``,
is whatever snapshot was newest at each of its 20 Hz frames, not one frame per snapshot).  The
live display showed the E-stop key's flag; the replay shows the E-stop whatever its source
(the key or the rig's E-stop button), as ``Snapshot.estop`` documents it: torque off.

Modes (any combination of the two):

* ``display`` ``"window"`` or ``"dummy"`` (SDL's dummy driver: no screen, for tests): the frames
  are played through the subject's display process (:class:`~bbw_sim.display.runner.DisplayProcess`)
  at real speed x ``speed``, frame i published at start + (t_i - t_0) / speed on the monotonic
  clock (absolute deadlines: a late frame never shifts the later ones).  The display draws at the
  trial's display rate x ``speed`` x :data:`DISPLAY_OVERSAMPLE` (at most
  :data:`MAX_DISPLAY_FRAME_RATE_HZ`; beyond that the screen skips frames, the recording never does).
  Esc / E (the E-stop keys) or closing the window stops the replay.
* ``record_frames`` DIR: one PNG per snapshot, ``frame_000001.png`` ..., drawn with the same
  renderer in this process (:class:`~bbw_sim.display.record.FrameRecorder`); with no display,
  as fast as possible.  DIR must be new or empty (:func:`refuse_frames_folder`).

The look (``display.yaml``) is found as :meth:`bbw_sim.display.loopside.LoopDisplay.start` finds
it: beside ``cfg``'s vehicle.yaml (a lab folder's), else the packaged one.  ``display.yaml`` is not
in the trial's log: a lab that changed it since shows the new look.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..display.record import refuse_frames_folder
from ..errors import LogError, UserError

__all__ = [
    "ReplayFrames",
    "ShowResult",
    "load_frames",
    "refuse_frames_folder",
    "show",
    "DISPLAY_CHOICES",
    "TRIAL_CSV",
    "TRIAL_JSONL",
]

TRIAL_CSV = "trial.csv"
TRIAL_JSONL = "trial.jsonl"
#: the trial event's mode of a real-time trial (run/live/driver.py): snapshot taken after the tick
REALTIME_MODE = "real-time"
#: the columns a frame is drawn from (read by name)
FRAME_COLUMNS = ("t_s", "gap_m", "visual_angle_rad", "speed_m_s", "phase", "abs_active")
ESTOP_REASON = "estop"  # the ``fault`` event's reason of an E-stop (run/live/link.py)
#: ``display`` values: a live display (``"auto"`` as bbw_sim.display.runner.choose_driver) or none
DISPLAY_CHOICES = ("window", "dummy", "auto")
NO_DISPLAY = (None, "off")

DISPLAY_OVERSAMPLE = 2.0  # -, the display process draws this many times per snapshot (no snapshot missed by jitter)
MAX_DISPLAY_FRAME_RATE_HZ = 120.0  # Hz, the fastest the replay display draws (timing.yaml's bound for display_rate_hz)
LATE_FRACTION = 0.5  # -, a frame published more than this fraction of its interval after its deadline is late
SPIN_S = 0.002  # s, sleep until this long before a deadline, then yield in a short spin
PROGRESS_PERIOD_S = 5.0  # s of wall time between two progress lines
DRAWN_TIMEOUT_S = 2.0  # s, for the display to draw the last frame before it is closed
TICK_TOLERANCE = 1e-6  # -, t_s / dt_s may be off a whole tick number by this (9 significant digits)


# --------------------------------------------------------------------------- what to draw
@dataclass
class ReplayFrames:
    """The snapshots of one trial, one per display frame, and where they came from."""

    folder: Path
    snapshots: list  # list[Snapshot], in time order
    rows: list[int]  # the trial.csv data row (0 = the first after the header) each snapshot was read from
    dt_s: float  # s, the trial's tick
    display_rate_hz: float  # Hz, the trial's display rate
    every: int  # ticks per display frame
    lead_width_m: float  # m, the lead car's width the trial ran with
    mode: str  # the trial event's mode
    estop_t_s: float  # s, the first E-stop (inf: none)
    notes: list[str]

    @property
    def frame_interval_s(self) -> float:
        """s of trial time between two snapshots."""
        return self.every * self.dt_s

    @property
    def span_s(self) -> float:
        """s of trial time from the first snapshot to the end of the last one's frame."""
        if not self.snapshots:
            return 0.0
        return self.snapshots[-1].t_s - self.snapshots[0].t_s + self.frame_interval_s


def _positive(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) and v > 0 else None


def _logged(ev: dict[str, Any], *keys: str) -> Any:
    """A value of the trial event's logged config (``config_resolved``), or None."""
    node: Any = ev.get("config_resolved")
    for k in keys:
        if not isinstance(node, dict):
            return None
        node = node.get(k)
    return node


def load_frames(folder: Path, cfg: Any = None) -> ReplayFrames:
    """The trial in ``folder`` as the display's snapshots (see the module's docstring).

    The display rate and the lead car's width are the trial's own (its logged ``config_resolved``);
    a log without them (bbw-sim 0.3 and older) takes them from ``cfg`` (None: the packaged defaults),
    with a note.  Anything missing or malformed is one :class:`~bbw_sim.errors.UserError` line naming
    the file."""
    from ..display.snapshot import Phase, Snapshot
    from ..io.triallog import read_rows, read_trial_events, rows_file

    folder = Path(folder)
    csv_path, jsonl = rows_file(folder), folder / TRIAL_JSONL
    notes: list[str] = []
    events = read_trial_events(folder, notes)
    ev = events[0]
    dt = _positive(ev.get("dt_s"))
    if dt is None:
        raise LogError(f"{jsonl} line 1: the trial event has no valid dt_s (a positive number of seconds)")
    rate = _positive(_logged(ev, "timing", "display_rate_hz"))
    width = _positive(_logged(ev, "vehicle", "lead_car", "width_m"))
    if rate is None or width is None:
        if cfg is None:
            from ..config import load_config

            cfg = load_config()
        where = cfg.files.get("timing", "timing.yaml")
        notes.append(
            f"{jsonl}: no logged config (an older log): display rate and lead car width from {Path(where).parent}"
        )
        rate = rate if rate is not None else cfg.timing.display_rate_hz
        width = width if width is not None else cfg.vehicle.lead_car.width_m
    every = max(1, int(round(1.0 / (rate * dt))))  # as TimingConfig.display_every

    rows = read_rows(csv_path, notes)
    lacking = [c for c in FRAME_COLUMNS if c not in rows]
    if lacking:
        raise LogError(
            f"{csv_path} line 1: no column {lacking[0]} (the display is drawn from {', '.join(FRAME_COLUMNS)})"
        )
    t = rows["t_s"]
    ticks = np.rint(t / dt)
    off = np.abs(t / dt - ticks) > TICK_TOLERANCE * np.maximum(1.0, ticks)
    if off.any() or not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(off | ~np.isfinite(t))[0])
        raise LogError(
            f"{csv_path} line {i + 2}: t_s = {float(t[i])!r} is not a whole number of ticks of "
            f"dt_s = {dt!r} s (corrupt log)"
        )
    k = ticks.astype(np.int64)
    live = ev.get("mode") == REALTIME_MODE
    estop_t = min(
        (
            float(e["t_s"])
            for e in events
            if e.get("event") == "fault" and e.get("reason") == ESTOP_REASON and _positive_or_zero(e.get("t_s"))
        ),
        default=math.inf,
    )
    phases = {int(p) for p in Phase}
    snaps: list[Any] = []
    used: list[int] = []
    n = len(k)
    for i in np.flatnonzero(k % every == 0).tolist():
        j = i + 1 if live and i + 1 < n and k[i + 1] == k[i] + 1 else i
        code = rows["phase"][j]
        if not (math.isfinite(code) and code == int(code) and int(code) in phases):
            raise LogError(f"{csv_path} line {j + 2}: phase = {float(code):g} is not a trial phase (corrupt log)")
        ts = float(t[i])
        snaps.append(
            Snapshot(
                ts,
                float(rows["gap_m"][j]),
                float(rows["visual_angle_rad"][j]),
                float(rows["speed_m_s"][j]),
                Phase(int(code)),
                bool(rows["abs_active"][j] != 0),
                ts >= estop_t,
                0,
                0,
            )
        )
        used.append(j)
    if not snaps:
        raise LogError(f"{csv_path}: no rows (nothing to show)")
    return ReplayFrames(folder, snaps, used, dt, rate, every, width, str(ev.get("mode", "?")), estop_t, notes)


def _positive_or_zero(value: Any) -> bool:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return False
    return math.isfinite(v) and v >= 0


# --------------------------------------------------------------------------- helpers
def _display_look(cfg: Any) -> Any:
    """display.yaml as LoopDisplay.start finds it: the run's config folder's copy, else the packaged one."""
    from ..config.display import load_display_config

    vehicle = cfg.files.get("vehicle") if cfg is not None else None
    lab_copy = Path(vehicle).parent / "display.yaml" if vehicle is not None else None
    return load_display_config(lab_copy if lab_copy is not None and lab_copy.is_file() else None)


def _check_speed(speed: float) -> float:
    v = _positive(speed)
    if v is None:
        raise UserError(f"--speed {speed!r}: a positive number (1 = real time, 2 = twice as fast)")
    return v


def _sleep_until(deadline: float) -> None:
    """Sleep on the monotonic clock until ``deadline`` (s): a plain sleep, then a short yielding spin."""
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        time.sleep(left - SPIN_S if left > SPIN_S else 0)


@dataclass
class ShowResult:
    """What :func:`show` did."""

    folder: Path
    frames: int  # snapshots played (published to the display, or recorded)
    total: int  # snapshots the trial has
    recorded: int  # PNG files written
    frames_folder: Path | None
    trial_span_s: float  # s of trial time played
    wall_s: float  # s it took
    late: int  # frames published late (behind their deadline by more than LATE_FRACTION of an interval)
    drawn: int  # frames the display process drew (0 without a display)
    driver: str | None  # "window" / "dummy" (after any fallback), None without a display
    stopped: str | None  # why it stopped early ("window closed", "E-stop key"), None: played to the end

    def line(self) -> str:
        what = []
        if self.driver is not None:
            speed = self.trial_span_s / self.wall_s if self.wall_s > 0 else math.inf
            what.append(
                f"shown on the {self.driver} display ({speed:.2f}x real time, {self.drawn} frames drawn"
                + (f", {self.late} late" if self.late else "")
                + ")"
            )
        if self.frames_folder is not None:
            what.append(f"{self.recorded} PNG frames in {self.frames_folder}")
        end = f"; stopped early ({self.stopped})" if self.stopped else ""
        return (
            f"replay {self.folder}: {self.frames} of {self.total} frames, {self.trial_span_s:.2f} s of trial "
            f"in {self.wall_s:.2f} s; " + "; ".join(what) + end
        )


# --------------------------------------------------------------------------- the mode
def show(
    folder: Path,
    display: str | None,
    record_frames: Path | None,
    speed: float = 1.0,
    cfg: Any = None,
    *,
    quiet: bool = False,
) -> ShowResult:
    """Re-render the trial in ``folder`` as its subject saw it; see the module's docstring.

    ``display``: ``"window"``, ``"dummy"`` (or ``"auto"``) plays it through the display process at real
    speed x ``speed``; None or ``"off"``: no display.  ``record_frames``: a new or empty folder for the PNG
    frames (with no display: as fast as possible).  At least one of the two.  ``cfg`` (a SimConfig, e.g.
    ``load_config(--config-dir)``) only says where display.yaml is, and the display rate and lead car width
    of a log too old to hold its own.  Prints a progress line every PROGRESS_PERIOD_S and a last line
    (:meth:`ShowResult.line`) unless ``quiet``.  Every error a user can cause is one UserError line."""
    from .. import console

    if display not in NO_DISPLAY and display not in DISPLAY_CHOICES:
        raise UserError(f"--display {display!r}: allowed: {', '.join(DISPLAY_CHOICES)} (or none)")
    live = display not in NO_DISPLAY
    if not live and record_frames is None:
        raise UserError("replay: nothing to show: give --display window|dummy and/or --record-frames DIR")
    speed = _check_speed(speed)
    record = Path(record_frames) if record_frames is not None else None
    refuse_frames_folder(record)
    frames = load_frames(Path(folder), cfg)
    for note in frames.notes:
        console.warn(note)
    look = _display_look(cfg)
    proc = None
    t0 = time.monotonic()
    played = late = 0
    stopped: str | None = None
    recorder = None
    try:
        if live:
            proc = _start_display(look, frames, display, speed)
        if record is not None:
            recorder = _recorder(record, look, frames.lead_width_m)
        shared = proc.shared if proc is not None else None
        interval = frames.frame_interval_s / speed  # s of wall time per frame
        first_t = frames.snapshots[0].t_s
        t0 = next_progress = time.monotonic()
        next_progress += PROGRESS_PERIOD_S
        for snap in frames.snapshots:
            if proc is not None:
                deadline = t0 + (snap.t_s - first_t) / speed
                _sleep_until(deadline)
                now = time.monotonic()
                if now - deadline > LATE_FRACTION * interval:
                    late += 1
                stopped = _display_stop_reason(proc, folder)
                if stopped is not None:
                    break
                shared.write(snap)
            if recorder is not None:
                recorder.add(snap)
            played += 1
            if not quiet and time.monotonic() >= next_progress:
                next_progress += PROGRESS_PERIOD_S
                console.info(
                    f"  replay: frame {played}/{len(frames.snapshots)}, "
                    f"{snap.t_s:.1f} of {frames.snapshots[-1].t_s:.1f} s of trial"
                )
        if proc is not None and stopped is None:
            # the last frame stays up for its own interval, and is drawn at least once
            drawn = proc.frames_drawn
            _sleep_until(t0 + (frames.snapshots[-1].t_s - first_t) / speed + interval)
            wait_end = time.monotonic() + DRAWN_TIMEOUT_S
            while proc.frames_drawn <= drawn and proc.is_alive() and time.monotonic() < wait_end:
                time.sleep(SPIN_S)
            stopped = _display_stop_reason(proc, folder)
        wall = time.monotonic() - t0
    finally:
        if proc is not None:
            proc.stop()
    played_span = (
        frames.snapshots[played - 1].t_s - frames.snapshots[0].t_s + frames.frame_interval_s if played else 0.0
    )
    result = ShowResult(
        Path(folder),
        played,
        len(frames.snapshots),
        recorder.frames if recorder else 0,
        record,
        played_span,
        wall,
        late,
        proc.frames_drawn if proc is not None else 0,
        proc.driver_used if proc is not None else None,
        stopped,
    )
    if not quiet:
        console.info(result.line())
    return result


def _start_display(look: Any, frames: ReplayFrames, display: str, speed: float) -> Any:
    from ..display.loopside import READY_TIMEOUT_S
    from ..display.runner import DisplayProcess
    from ..display.snapshot import SharedSnapshot

    rate = min(frames.display_rate_hz * speed * DISPLAY_OVERSAMPLE, MAX_DISPLAY_FRAME_RATE_HZ)
    proc = DisplayProcess(
        SharedSnapshot(),
        look,
        lead_width_m=frames.lead_width_m,
        driver=None if display == "auto" else display,
        frame_rate_hz=rate,
    ).start()
    if not proc.wait_ready(READY_TIMEOUT_S):
        proc.stop()
        raise UserError(
            f"the display did not open within {READY_TIMEOUT_S:.0f} s (--display dummy runs without a screen)"
        )
    return proc


def _recorder(folder: Path, look: Any, lead_width_m: float) -> Any:
    """A FrameRecorder drawing with the replay's display.yaml (FrameRecorder itself takes the packaged one)."""
    from ..display.record import FrameRecorder
    from ..display.renderer import Renderer

    recorder = FrameRecorder(folder, lead_width_m)
    recorder.renderer = Renderer(look, lead_width_m)
    return recorder


def _display_stop_reason(proc: Any, folder: Path) -> str | None:
    """Why the live replay must stop now: the viewer closed the window or pressed an E-stop key
    (None: go on); a display process that died is one UserError line."""
    from ..display.channels import EventKind

    for ev in proc.events.poll():
        if ev.kind == EventKind.QUIT:
            return "window closed"
        if ev.kind == EventKind.ESTOP:
            return "E-stop key"
    if not proc.is_alive():
        raise UserError(f"the display process ended (exit code {proc.exitcode}) while replaying {folder}")
    return None
