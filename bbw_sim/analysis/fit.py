"""``bbw-sim fit``: a pedal feel identified from logged stroke, stroke rate and force (sec. 2.1).

The paper measures a pedal (stroke x, its rate dx/dt and the pedal force F), fits eq. 8
(a stroke simulator with vacuum booster) or eq. 10 (without) by least squares and draws the
result as an impedance surface (Fig. 5).  This module does the same with our logs, and writes
the fit as a feel entry that ``config/pedal.yaml`` accepts, so a pedal measured on the rig can
be rendered by Models 1-5.

**Logs.**  A LOG is a trial folder holding ``trial.csv`` or a bare CSV file; columns are read
by name (:func:`bbw_sim.io.triallog.read_rows`, which drops a row torn by a crash and says so):
``pedal_stroke_m``, ``pedal_velocity_m_s`` and the force fitted.  Several logs are fitted
together, as one data set.

**Which force.**  ``pedal_force_n`` is the force the rendered feel commanded (the program's
own F(x, dx/dt)); ``pad_force_n`` is the foot's force on the pad as the rig's force sensor
measured it (the simulated leg's in simulated time).  ``--force auto`` (the default) fits
``pad_force_n`` when every log is a real-time rig log (its ``wall_s`` is finite) with a finite
``pad_force_n``: that is what the foot felt, motor lag, friction and all, and what a measured
pedal is.  Otherwise it fits ``pedal_force_n``: a simulated log's pad force is the simulated
leg's, which carries the pedal's inertia (m d2x/dt2, not part of eq. 8 or 10), and a bare CSV
of a pedal measured elsewhere holds its force there.  ``--force pedal|pad`` chooses by hand.

**Which rows** (:func:`select_rows`; large logs are mostly the cruise before the lead car brakes):

* stroke, rate and force finite;
* the pedal pressed and inside the feel's domain: ``PRESSED_STROKE_M < x <= max_stroke_m``
  (pedal.yaml).  At rest the pedal sits on its rest stop, and beyond full stroke on the rig's end
  stop: neither is the feel.  A held pedal (dx/dt = 0) is kept: it shows the static stiffness;
* the nominal feel rendered: ``stiffness_scale`` 1 (Models 3 and 4 soften it) and ``enabled`` 1
  (torque on), where the log has those columns;
* the ABS pulsation taken out: ``vibration_n`` is subtracted from the force (Models 2 and 5);
* for the pad force, the foot on the pad: ``pad_force_n > PAD_CONTACT_FORCE_N`` (a pedal returning
  on its own has no foot force, and a foot cannot pull).

**Output.**  Each parameter with its 95 % confidence interval (:mod:`.sysid`: the covariance
``s^2 (J^T J)^-1``, Student's t with n - p degrees of freedom), the residual RMS and R^2; with
``--out FEEL.yaml`` the fit as a pedal.yaml feel entry, indented as under ``feels:`` so that it can be
pasted there as it is (its header says how; :func:`render_hint`).  A writer never overwrites.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, UserError
from ..io.triallog import read_rows, rows_file
from .sysid import CONFIDENCE, Fit, FitError, SingularFitError, fit_booster_feel, fit_linear_feel

STROKE = "pedal_stroke_m"
VELOCITY = "pedal_velocity_m_s"
FORCE_COLUMNS = {"pedal": "pedal_force_n", "pad": "pad_force_n"}
VIBRATION = "vibration_n"
STIFFNESS = "stiffness_scale"
ENABLED = "enabled"
WALL = "wall_s"
TRIAL_CSV = "trial.csv"
FORCE_CHOICES = ("auto", "pedal", "pad")

#: m, a pedal is pressed above this stroke (1 mm: a pedal at rest reads 0, within a sensor count or two).
PRESSED_STROKE_M = 0.001
#: N, with the pad force: the foot is on the pad above this force (a returning pedal without a foot reads ~0).
PAD_CONTACT_FORCE_N = 1.0
#: -, the stiffness factor of the nominal feel (stiffness_scale of Models 3 and 4 before they soften).
NOMINAL_STIFFNESS = 1.0
#: 0/1, the ``enabled`` flag of a row whose torque was on.
TORQUE_ON = 1.0
#: Rows beyond the parameter count a fit needs (residual degrees of freedom): fewer give a t interval
#: that is wide and an R^2 that says little.
MIN_RESIDUAL_DOF = 10
MM_PER_M = 1000.0

#: The feels ``--feel`` fits: the pedal.yaml ``kind`` each is written as, and its equation.
KINDS = {"linear": "linear_eq10", "booster": "booster_eq8"}
EQUATIONS = {
    "linear": "eq. 10, F = C1 x + C2 dx/dt",
    "booster": "eq. 8, F = -C1/(C2 + C3 x) + C4/(C5 - C3 x) + C6 + C7 x + C8 dx/dt + C9 dx/dt|dx/dt|",
}
#: The unit of each parameter (the keys of pedal.yaml's linear_eq10 and booster_eq8 entries).
UNITS = {
    "c1_n_per_m": "N/m",
    "c2_n_s_per_m": "N*s/m",
    "c1": "N*m",
    "c2": "m",
    "c3": "-",
    "c4": "N*m",
    "c5": "m",
    "c6": "N",
    "c7": "N/m",
    "c8": "N*s/m",
    "c9": "N*s^2/m^2",
}
DEFAULT_NAME = "measured"
#: A feel's name: a plain YAML key (letters, digits, _ and -, starting with a letter).
FEEL_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*")
FEEL_SUFFIXES = (".yaml", ".yml")
#: Layout of the written entry: indented as under pedal.yaml's ``feels:``, comments from this column.
YAML_INDENT = "  "
COMMENT_COLUMN = 35
#: How many logs an error or summary line names before "and N more".
NAMED_LOGS = 2
PERCENT = 100.0
#: Significant digits shown: of an interval's half-width, and the least and most of an estimate.
HALF_WIDTH_DIGITS = 2
MIN_SHOWN_DIGITS = 3
MAX_SHOWN_DIGITS = 9

#: ``check_feels(where, data)``: ``data`` (a ``feels:`` mapping, or None: read ``where``) checked by the
#: pedal.yaml schema in use; the checked feels by name, or a :class:`ConfigError` naming ``where``.
#: The CLI passes it (analysis/ imports no config, tests/house/test_architecture.py).
CheckFeels = Callable[[Path, "dict[str, Any] | None"], "dict[str, Any]"]


@dataclass(frozen=True)
class Points:
    """The rows of the logs that show the feel (:func:`select_rows`), all logs together."""

    x: np.ndarray  # m, stroke
    xd: np.ndarray  # m/s, stroke rate
    force: np.ndarray  # N, the force fitted (vibration overlay subtracted)
    sources: tuple[Path, ...]  # the CSV files read
    force_column: str
    force_reason: str
    rows_read: int
    selection: str  # one line: which rows were kept
    notes: tuple[str, ...] = ()  # what the readers dropped (a torn last row)

    @property
    def where(self) -> str:
        return logs_label(self.sources)


def logs_label(paths: Sequence[Path]) -> str:
    shown = ", ".join(str(p) for p in paths[:NAMED_LOGS])
    rest = len(paths) - NAMED_LOGS
    return shown + (f" and {rest} more log{'s' * (rest > 1)}" if rest > 0 else "")


def csv_of(log: Path) -> Path:
    """The rows file of a LOG: ``LOG/trial.csv`` (or ``LOG/trial.parquet``) for a trial folder, else LOG itself."""
    log = Path(log)
    if log.is_dir():
        csv = rows_file(log)
        if not csv.is_file():
            raise UserError(
                f"{log}: no {TRIAL_CSV} in this folder (a LOG is a trial folder holding {TRIAL_CSV} "
                f"or trial.parquet, or a CSV file)"
            )
        return csv
    if not log.exists():
        raise UserError(f"{log}: no such file or folder")
    if log.suffix.lower() in FEEL_SUFFIXES:
        raise UserError(f"{log}: a YAML file, not a log (a LOG is a trial folder holding {TRIAL_CSV}, or a CSV file)")
    return log


def _finite_somewhere(rows: dict[str, np.ndarray], column: str) -> bool:
    return column in rows and bool(np.isfinite(rows[column]).any())


def choose_force(force: str, tables: Sequence[tuple[Path, dict[str, np.ndarray]]]) -> tuple[str, str]:
    """(the force column to fit, why): see the module docstring."""
    pedal, pad = FORCE_COLUMNS["pedal"], FORCE_COLUMNS["pad"]
    if force == "pedal":
        return pedal, f"{pedal} (--force pedal): the force the rendered feel commanded"
    if force == "pad":
        for csv, rows in tables:
            if pad in rows and not _finite_somewhere(rows, pad):
                raise UserError(
                    f"{csv}: {pad} is nan on every row (no pad force sensor in this log): use --force pedal"
                )
        return pad, f"{pad} (--force pad): the foot's force on the pad, measured"
    if force != "auto":
        raise UserError(f"unknown --force {force!r}: choose one of {', '.join(FORCE_CHOICES)}")
    if all(_finite_somewhere(rows, WALL) and _finite_somewhere(rows, pad) for _, rows in tables):
        return pad, (
            f"{pad} (auto: real-time rig logs with a pad force sensor: what the foot felt, "
            f"the motor's lag and friction included)"
        )
    return pedal, (
        f"{pedal} (auto: the force the rendered feel commanded; {pad} is fitted by default only "
        f"from real-time rig logs with a pad force sensor)"
    )


def select_rows(rows: dict[str, np.ndarray], force_column: str, max_stroke_m: float) -> np.ndarray:
    """The mask of the rows that show the feel (module docstring, "Which rows")."""
    x, xd, f = rows[STROKE], rows[VELOCITY], rows[force_column]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(x) & np.isfinite(xd) & np.isfinite(f) & (x > PRESSED_STROKE_M) & (x <= max_stroke_m)
        if STIFFNESS in rows:
            ok &= rows[STIFFNESS] == NOMINAL_STIFFNESS
        if ENABLED in rows:
            ok &= rows[ENABLED] == TORQUE_ON
        if force_column == FORCE_COLUMNS["pad"]:
            ok &= f > PAD_CONTACT_FORCE_N
    return ok


def selection_text(
    force_column: str, max_stroke_m: float, columns: Iterable[str] = (STIFFNESS, ENABLED, VIBRATION)
) -> str:
    """One line saying which rows were kept, naming only the optional columns the logs have."""
    have = set(columns)
    parts = [f"{PRESSED_STROKE_M * MM_PER_M:g} mm < stroke <= {max_stroke_m * MM_PER_M:g} mm"]
    if STIFFNESS in have:
        parts.append("nominal stiffness")
    if ENABLED in have:
        parts.append("torque on")
    if VIBRATION in have:
        parts.append(f"{VIBRATION} subtracted")
    if force_column == FORCE_COLUMNS["pad"]:
        parts.append(f"{force_column} > {PAD_CONTACT_FORCE_N:g} N")
    return ", ".join(parts)


def load_points(logs: Iterable[Path], force: str = "auto", *, max_stroke_m: float) -> Points:
    """Read the logs and keep the rows that show the feel."""
    notes: list[str] = []
    tables = []
    for log in logs:
        csv = csv_of(log)
        tables.append((csv, read_rows(csv, notes)))
    if not tables:
        raise UserError("no LOG given: name trial folders or CSV files")
    column, reason = choose_force(force, tables)
    xs, vs, fs = [], [], []
    rows_read = 0
    for csv, rows in tables:
        missing = [c for c in (STROKE, VELOCITY, column) if c not in rows]
        if missing:
            raise UserError(
                f"{csv}: no column {', '.join(repr(c) for c in missing)} (a LOG needs {STROKE}, "
                f"{VELOCITY} and {column})"
            )
        ok = select_rows(rows, column, max_stroke_m)
        f = rows[column]
        if VIBRATION in rows:
            vib = rows[VIBRATION]
            f = f - np.where(np.isfinite(vib), vib, 0.0)
        xs.append(rows[STROKE][ok])
        vs.append(rows[VELOCITY][ok])
        fs.append(f[ok])
        rows_read += rows[STROKE].size
    return Points(
        np.concatenate(xs),
        np.concatenate(vs),
        np.concatenate(fs),
        tuple(c for c, _ in tables),
        column,
        reason,
        rows_read,
        selection_text(column, max_stroke_m, {c for _, r in tables for c in r}),
        tuple(notes),
    )


@dataclass(frozen=True)
class FeelFit:
    """One identified feel: the least-squares :class:`~.sysid.Fit` and the points it came from."""

    kind: str  # "linear" or "booster"
    fit: Fit
    points: Points
    name: str = DEFAULT_NAME

    def entry(self) -> dict[str, Any]:
        """The pedal.yaml ``feels:`` entry: ``kind`` and the parameters by their config keys."""
        return {"kind": KINDS[self.kind], **self.fit.as_dict()}

    @property
    def title(self) -> str:
        return f"{self.kind} feel '{self.name}' ({EQUATIONS[self.kind]})"

    def table_rows(self) -> list[tuple[str, str, str, str, str, str]]:
        """(parameter, estimate, +- half-width, CI low, CI high, unit) as text, one row per parameter,
        each number with the digits its interval makes significant (:func:`significant_digits`)."""
        lo, hi = self.fit.intervals()
        hw = self.fit.half_widths()
        free = self.fit.free or (True,) * len(self.fit.names)
        out = []
        for n, v, h, a, b, is_free in zip(self.fit.names, self.fit.params, hw, lo, hi, free):
            if is_free:
                d = significant_digits(v, h)
                out.append((n, f"{v:.{d}g}", f"{h:.{HALF_WIDTH_DIGITS}g}", f"{a:.{d}g}", f"{b:.{d}g}", UNITS[n]))
            else:
                out.append((n, f"{v:g}", "held", "", "", UNITS[n]))
        return out

    def summary_lines(self) -> list[str]:
        p, f = self.points, self.fit
        lines = [
            f"fitted {f.rows} of {p.rows_read} rows of {p.where} ({p.selection})",
            f"force fitted: {p.force_reason}",
            f"residual RMS {f.rms_residual_n:.4g} N, R^2 {f.r_squared:.6f}, {f.dof} residual degrees of "
            f"freedom; {CONFIDENCE * PERCENT:g} % intervals from Student's t (they assume independent "
            f"residuals: on 1 kHz samples of a smooth movement a lower bound of the uncertainty)",
        ]
        if f.at_bound:
            lines.append(
                f"on a bound of the search (a pole at the edge of the pedal's travel): "
                f"{', '.join(f.at_bound)}; their intervals mean little"
            )
        return lines

    def yaml_text(self) -> str:
        """The FEEL.yaml file: a header saying where it came from and how to use it, then the entry
        indented as under pedal.yaml's ``feels:`` (paste it there as it is)."""
        p, f = self.points, self.fit
        lo, hi = f.intervals()
        free = f.free or (True,) * len(f.names)
        head = [f"# bbw-sim fit --feel {self.kind}: {EQUATIONS[self.kind]}", "# identified from:"]
        head += [f"#   {_one_line(str(s))}" for s in p.sources]
        head += [
            f"# force fitted: {p.force_reason}",
            f"# rows: {f.rows} of {p.rows_read} ({p.selection})",
            f"# residual RMS {f.rms_residual_n:.4g} N, R^2 {f.r_squared:.6f}; "
            f"{CONFIDENCE * PERCENT:g} % confidence intervals (Student's t, {f.dof} dof) beside the values",
            "# A pedal.yaml feel: paste the lines below under `feels:` in LAB/config/pedal.yaml (bbw-sim init LAB),",
            f"# set `feel: {self.name}` for the models that should render it in LAB/config/models.yaml, and run",
            "# bbw-sim --config-dir LAB/config ...  (bbw-sim surface THIS_FILE draws it)",
        ]
        body = [
            f"{YAML_INDENT}{self.name}:",
            _commented(f"{YAML_INDENT * 2}kind: {KINDS[self.kind]}", EQUATIONS[self.kind]),
        ]
        for n, v, a, b, is_free in zip(f.names, f.params, lo, hi, free):
            d = significant_digits(v, (b - a) / 2.0)
            why = (
                f"{UNITS[n]}, {CONFIDENCE * PERCENT:g}% CI [{a:.{d}g}, {b:.{d}g}]"
                if is_free
                else f"{UNITS[n]}, held (eq. 8 is unchanged when C1..C5 are scaled together)"
            )
            body.append(_commented(f"{YAML_INDENT * 2}{n}: {float(v)!r}", why))
        return "\n".join(head + body) + "\n"


def significant_digits(value: float, half_width: float) -> int:
    """Digits that show ``value`` down to two digits of its interval's half-width (within bounds)."""
    if not (math.isfinite(value) and math.isfinite(half_width)) or value == 0.0 or half_width <= 0.0:
        return MAX_SHOWN_DIGITS if half_width == 0.0 else MIN_SHOWN_DIGITS
    d = math.floor(math.log10(abs(value))) - math.floor(math.log10(half_width)) + HALF_WIDTH_DIGITS
    return max(MIN_SHOWN_DIGITS, min(MAX_SHOWN_DIGITS, d))


def _one_line(text: str) -> str:
    return text.replace("\r", "?").replace("\n", "?")


def _commented(line: str, comment: str) -> str:
    return f"{line.ljust(COMMENT_COLUMN - 1)} # {comment}"


def fit_points(points: Points, kind: str, *, max_stroke_m: float, name: str = DEFAULT_NAME) -> FeelFit:
    """Fit eq. 10 (``linear``) or eq. 8 (``booster``, its poles kept off [0, max_stroke_m]) to the points."""
    if kind not in KINDS:
        raise UserError(f"unknown feel kind {kind!r}: choose one of {', '.join(KINDS)}")
    n_params = 2 if kind == "linear" else 8
    need = n_params + MIN_RESIDUAL_DOF
    if points.x.size < need:
        raise UserError(
            f"{points.where}: only {points.x.size} rows show the pedal pressed ({points.selection}); "
            f"the {kind} fit needs at least {need}: log a trial in which the pedal is pressed"
        )
    try:
        if kind == "linear":
            fit = fit_linear_feel(points.x, points.xd, points.force)
        else:
            fit = fit_booster_feel(points.x, points.xd, points.force, domain=(0.0, max_stroke_m))
    except SingularFitError as exc:
        raise UserError(
            f"{points.where}: singular fit: the {exc.rows} rows fitted do not determine "
            f"{', '.join(exc.names)} (x and dx/dt never vary independently enough): log presses "
            f"of different depths at different speeds"
        ) from None
    except FitError as exc:
        raise UserError(f"{points.where}: {exc}") from None
    if not np.all(np.isfinite(fit.params)) or not np.all(np.isfinite(fit.std_errors())):
        raise UserError(f"{points.where}: the {kind} fit did not converge to finite parameters")
    return FeelFit(kind, fit, points, name)


@dataclass(frozen=True)
class FitOutcome:
    """What ``bbw-sim fit`` did: the fit, the file it wrote (or None) and, if the schema refused the
    fitted entry, why (then nothing was written)."""

    feel: FeelFit
    written: Path | None
    refused: str | None = None
    notes: tuple[str, ...] = field(default=())
    hint: tuple[str, ...] = ()

    def lines(self) -> list[str]:
        """What the terminal shows below the parameter table."""
        out = self.feel.summary_lines()
        if self.refused is not None:
            return out
        if self.written is not None:
            out.append(f"wrote {self.written}: the pedal.yaml feel '{self.feel.name}'")
        else:
            out += ["the pedal.yaml feel (no --out: nothing written):", self.feel.yaml_text().rstrip("\n")]
        return out + list(self.hint)


def render_hint(name: str, out: Path | None) -> tuple[str, ...]:
    what = f"{out}'s lines" if out is not None else "the lines above"
    return (
        f"to render it with Models 1-5: bbw-sim init LAB (once), paste {what} under `feels:` in "
        f"LAB/config/pedal.yaml, set `feel: {name}` for those models in LAB/config/models.yaml "
        f"(models.<N>.feel), then run e.g. bbw-sim --config-dir LAB/config trial --model 3 "
        f"--situation emergency-wet --out runs/t1",
    )


def fit_logs(
    logs: Sequence[Path],
    kind: str,
    *,
    force: str = "auto",
    out: Path | None = None,
    name: str = DEFAULT_NAME,
    max_stroke_m: float,
    check_feels: CheckFeels,
) -> FitOutcome:
    """``bbw-sim fit``: read the logs, fit, check the entry against the pedal schema, write FEEL.yaml."""
    if not FEEL_NAME.fullmatch(name):
        raise UserError(f"bad --name {name!r}: a feel's name is letters, digits, _ and -, starting with a letter")
    if out is not None:
        if out.suffix.lower() not in FEEL_SUFFIXES:
            raise UserError(f"--out {out}: a feel file ends in .yaml (bbw-sim surface tells a feel from a log by it)")
        _refuse_existing(out)
    points = load_points(logs, force, max_stroke_m=max_stroke_m)
    feel = fit_points(points, kind, max_stroke_m=max_stroke_m, name=name)
    where = out if out is not None else Path(f"<{name}>")
    try:
        check_feels(where, {name: feel.entry()})
    except ConfigError as exc:
        key = exc.key.rsplit(".", 1)[-1]
        return FitOutcome(
            feel,
            None,
            f"{points.where}: the fitted {key} = {exc.value!r} is not one pedal.yaml "
            f"accepts ({exc.allowed}); nothing written",
            points.notes,
        )
    if out is not None:
        write_new(out, feel.yaml_text())
    return FitOutcome(feel, out, None, points.notes, render_hint(name, out))


def _refuse_existing(path: Path) -> None:
    if path.exists() or path.is_symlink():
        raise UserError(f"{path} already exists and is never overwritten: choose another --out")


def write_new(path: Path, text: str) -> None:
    """Write a new file (flushed and fsynced); an existing one is refused, never overwritten."""
    try:
        with open(path, "x", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    except FileExistsError:
        raise UserError(f"{path} already exists and is never overwritten: choose another --out") from None
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None


def feel_statistics(model_force: np.ndarray, force: np.ndarray) -> tuple[float, float]:
    """(residual RMS in N, R^2) of a feel's force against measured force."""
    res = force - model_force
    sst = float(np.sum((force - force.mean()) ** 2)) if force.size else 0.0
    rms = float(np.sqrt(np.mean(res**2))) if force.size else math.nan
    return rms, (1.0 - float(res @ res) / sst if sst > 0.0 else math.nan)
