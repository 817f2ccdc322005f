"""The study's logs, estimated before it starts: a study whose logs do not fit on the disk of its
``--out`` is refused in one line (each trial still checks for room for its worst case as it starts)."""

from __future__ import annotations

from pathlib import Path

from ..errors import UserError
from ..io.diskspace import MB, free_bytes, margin
from ..io.triallog import row_writer
from ..trial import COLUMNS, SimConfig
from .files import DEFAULT_ROWS_NAME

#: Bytes a subject's logs take, measured with the default config: a cell of the rows file takes its
#: writer's ``typical_bytes_per_value`` (bbw_sim.io.rows_csv, bbw_sim.io.rows_parquet), and a trial lasts
#: 17.3 s of simulated time on average over the four situations (park2005.yaml's comment, measured with
#: bbw_sim.timebase.simulated.run_trial); a scenario's max_trial_s caps it.
TYPICAL_TRIAL_S = 17.3  # s
TRIAL_FILES_BYTES = 16 * 1024  # B, a trial's trial.jsonl (with the resolved config) and completion marker
SESSION_FILES_BYTES = 64 * 1024  # B, a session's session.json, session.jsonl, summary.csv, columns.json


def subject_log_bytes(cfg: SimConfig, trials: int, rows_name: str = DEFAULT_ROWS_NAME) -> int:
    """B, the estimated logs of one subject's session of ``trials`` trials, its rows in ``rows_name`` files
    (typical, not a bound: each trial still checks for room for its worst case before it starts)."""
    trial_s = min(TYPICAL_TRIAL_S, cfg.scenario.max_trial_s)
    per_trial = (
        len(COLUMNS) * row_writer(rows_name).typical_bytes_per_value * (cfg.control_rate_hz * trial_s + 1)
        + TRIAL_FILES_BYTES
    )
    return int(trials * per_trial + SESSION_FILES_BYTES)


def check_disk(
    out: Path, cfg: SimConfig, trials: int, subjects_left: int, subjects: int, rows_name: str = DEFAULT_ROWS_NAME
) -> int:
    """Refuse, in one line, a study whose logs (estimated) do not fit on the disk of ``out`` (times the
    free-space margin, bbw_sim.io.diskspace); the estimate in bytes."""
    need = subject_log_bytes(cfg, trials, rows_name) * subjects_left
    m = margin()
    if m == 0:
        return need
    try:
        free = free_bytes(out)
    except OSError as exc:
        raise UserError(f"cannot see the free space for {out}: {exc.strerror}") from None
    if need * m > free:
        raise UserError(
            f"a study of {subjects} drivers x {trials} trials writes about {size_text(need)} of logs "
            f"({subjects_left} drivers to run, x{m:g} margin: {size_text(need * m)}); {out} has "
            f"{size_text(free)} free: choose fewer drivers or another --out"
        )
    return need


def size_text(b: float) -> str:
    """``b`` bytes for a message: TB, GB, MB with one decimal, else kB."""
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", MB)):
        if b >= f:
            return f"{b / f:.1f} {unit}"
    return f"{b / 1e3:.0f} kB"
