"""The trial log: a contract that users and other tools read (README: "The trial log").

Two files per trial, side by side:

* ``<stem>.csv``   one row per control tick (1 ms), a header row, SI units;
  the columns are :data:`COLUMNS`, in that order; booleans are 0/1; a value
  the simulator cannot know in a given set-up (e.g. the CNS command of a real
  subject) is ``nan``.
* ``<stem>.jsonl`` the trial's metadata and events, one JSON object per line,
  in time order: first ``{"event": "trial", ...}`` (model, situation, road,
  seed, ...), then ``lead_brake``, ``abs_on``, ``abs_off``, ``collision``,
  ``stop``, ... and last ``{"event": "end", ...}`` with the outcome.

Rows are written as they come and flushed at least every
``FLUSH_PERIOD_ROWS`` rows (100 ms of trial time), so a crash loses at most
that much.  Numbers are written with ``VALUE_FORMAT`` (9 significant digits:
0.01 mm in 10 km, 0.1 Pa in 10 MPa), so the same trial gives the same bytes.
Nothing is ever overwritten.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any, Iterable, Sequence

from ..errors import LogError, UserError

COLUMNS: tuple[str, ...] = (
    "t_s",  # s, tick time from the start of the trial
    "pedal_stroke_m",  # m, measured stroke (0 at rest, positive pressed)
    "pedal_velocity_m_s",  # m/s, filtered stroke rate the feel uses
    "pedal_force_n",  # N, force the active pedal feel renders (vibration included, end stops not)
    "motor_torque_nm",  # N*m, torque commanded to the motor (after limits)
    "wheel_speed_rad_s",  # rad/s, omega (eq. 11)
    "speed_m_s",  # m/s, v (eq. 11)
    "slip",  # -, lambda (eq. 13)
    "brake_pressure_pa",  # Pa, wheel-cylinder pressure P (eq. 15)
    "abs_active",  # 0/1
    "gap_m",  # m, bumper-to-bumper distance to the lead car
    "lead_speed_m_s",  # m/s
    "master_pressure_pa",  # Pa, P* (eq. 15)
    "brake_torque_nm",  # N*m, T = K P (eq. 16)
    "friction_force_n",  # N, F = mu M g (eq. 12)
    "position_m",  # m, distance travelled
    "visual_angle_rad",  # rad, lead car's 2 atan(w/(2d))
    "stiffness_scale",  # -, factor on the static pedal stiffness (Models 3, 4)
    "vibration_n",  # N, vibration overlay in pedal_force_n
    "pad_force_n",  # N, foot force on the pad (simulated leg, or the rig's force sensor; nan if none)
    "cns_command_m",  # m, the driver's CNS command x0 (simulated driver only; nan otherwise)
    "phase",  # int, trial phase (bbw_sim.phases.Phase)
    "pedal_state_age_s",  # s, age of the PedalState this tick used (real time; 0 in simulated time)
)
FLUSH_PERIOD_ROWS = 100
VALUE_FORMAT = "%.9g"


class TrialLogWriter:
    """Writes ``<stem>.csv`` and ``<stem>.jsonl`` in ``folder``; never overwrites."""

    def __init__(self, folder: str | Path, stem: str = "trial", columns: Sequence[str] = COLUMNS) -> None:
        self.folder = Path(folder)
        self.csv_path = self.folder / f"{stem}.csv"
        self.events_path = self.folder / f"{stem}.jsonl"
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create output folder {self.folder}: {exc.strerror}") from None
        for p in (self.csv_path, self.events_path):
            if p.exists():
                raise UserError(f"{p} already exists; logs are never overwritten: choose another --out")
        try:
            self._csv = open(self.csv_path, "x", newline="", encoding="utf-8")
            self._events = open(self.events_path, "x", encoding="utf-8")
        except OSError as exc:
            raise UserError(f"cannot write logs in {self.folder}: {exc.strerror}") from None
        self._csv.write(",".join(columns) + "\n")
        self._fmt = VALUE_FORMAT.__mod__
        self._pending = 0
        self.rows = 0

    def row(self, values: Sequence[float | int | bool]) -> None:
        self._csv.write(",".join(map(self._fmt, values)) + "\n")
        self.rows += 1
        self._pending += 1
        if self._pending >= FLUSH_PERIOD_ROWS:
            self._csv.flush()
            self._pending = 0

    def rows_many(self, rows: Iterable[Sequence[float | int | bool]]) -> None:
        for r in rows:
            self.row(r)

    def flush(self) -> None:
        self._csv.flush()
        self._pending = 0

    def event(self, name: str, **fields: Any) -> None:
        rec = {"event": name, **{k: _jsonable(v) for k, v in fields.items()}}
        self._events.write(json.dumps(rec, sort_keys=False, allow_nan=False) + "\n")
        self._events.flush()

    def close(self) -> None:
        for f in (self._csv, self._events):
            if not f.closed:
                f.flush()
                f.close()

    def __enter__(self) -> "TrialLogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _jsonable(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if hasattr(v, "item"):  # numpy scalar
        return v.item()
    return v


# ------------------------------------------------------------------ reading
def read_events(path: str | Path) -> list[dict[str, Any]]:
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise LogError(f"cannot read {p}: {exc.strerror}") from None
    out = []
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            raise LogError(f"{p} line {i} is not valid JSON (corrupt or truncated log)") from None
    return out


def read_rows(path: str | Path) -> dict[str, "Any"]:
    """Read a trial CSV into a dict of numpy arrays, one per column."""
    import numpy as np

    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise LogError(f"cannot read {p}: {exc.strerror}") from None
    reader = csv.reader(io.StringIO(text))
    try:
        header = next(reader)
    except StopIteration:
        raise LogError(f"{p} is empty (corrupt or truncated log)") from None
    rows = list(reader)
    if rows and len(rows[-1]) != len(header):
        rows = rows[:-1]  # a row cut by a crash
    try:
        data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    except ValueError:
        raise LogError(f"{p} has rows that are not numbers of {len(header)} columns (corrupt log)") from None
    return {name: data[:, i] for i, name in enumerate(header)}
