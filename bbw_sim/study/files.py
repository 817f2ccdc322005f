"""The study's folder (``--out DIR``) and its files::

    DIR/study.json       the study: drivers, seed, protocol and --vary (SHA-256), the config's digest,
                         each driver's label, index and seed; status running|stopped|complete
    DIR/study.jsonl      events: start, resume, driver (done or skipped), analysis, end (fsynced lines)
    DIR/protocol.yaml    the protocol the sessions run (a copy: workers on other machines read it here)
    DIR/vary.yaml        the --vary file (a copy, for the record)
    DIR/sessions/        the sessions layout (bbw_sim/io/session.py): participants.tsv (with each
                         driver's traits), sub-001/ses-01, sub-002/ses-01, ...
    DIR/analysis/        Table 1, Figs. 12-14, report.html (with the comparison), comparison.csv/.md
    DIR/.staging/<label>/  a driver's session while it runs; one rename moves it into sessions/ once
                         complete, so a driver in sessions/ is finished and is never run again

Here: the manifest (study.json) and its events (study.jsonl), a study opened anew or resumed, and
what a subject's session folder says (its status, its completed trials and their rows).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

from .. import __version__
from ..errors import UserError
from ..io.files import now_iso, sha256_file, write_atomic
from ..io.session import STATUS_COMPLETE
from ..trial import SimConfig
from .subjects import StudySubject

STUDY_JSON, STUDY_EVENTS, PROTOCOL_COPY, VARY_COPY = "study.json", "study.jsonl", "protocol.yaml", "vary.yaml"
SESSIONS, ANALYSIS, STAGING = "sessions", "analysis", ".staging"
TOKEN_FILE = ".study-token"  # what the client wrote: a worker that cannot read it does not share --out
STOP_FILE = ".stop"  # written when the study is stopped (Ctrl-C): a chunk starts no further subject
SESSION_LABEL = "ses-01"  # each subject has one session (bbw_sim/io/session.py numbers them from 01)
STATUS_RUNNING, STATUS_STOPPED, STATUS_COMPLETE_STUDY = "running", "stopped", "complete"
#: The study's trial rows file: Parquet (exact and about ten times cheaper to write and read than CSV;
#: bbw_sim.io.triallog.ROW_WRITERS); --log-format csv for text logs.  study.json says its format as row_format.
DEFAULT_ROWS_NAME = "trial.parquet"
#: What study.json must hold as it is for the study in a folder to be resumed.
SAME_STUDY_KEYS = ("drivers", "seed", "protocol_sha256", "config_resolved_sha256", "bbw_sim_version", "row_format")


# ---------------------------------------------------------------------------------------------- a subject's session
def session_status(ses: Path) -> str | None:
    """The status in a session folder's session.json; None when there is none (or it cannot be read)."""
    try:
        return json.loads((ses / "session.json").read_text(encoding="utf-8")).get("status")
    except (OSError, ValueError):
        return None


def final_session(out: Path, label: str) -> Path:
    """Where subject ``label``'s session is once finished (DIR/sessions/sub-<label>/ses-01)."""
    return out / SESSIONS / f"sub-{label}" / SESSION_LABEL


def finished(out: Path, s: StudySubject) -> bool:
    return session_status(final_session(out, s.label)) == STATUS_COMPLETE


def logged_rows(ses: Path) -> tuple[int, int]:
    """(completed trials, their rows) of a session folder, from the trials' completion markers."""
    trials = rows = 0
    for d in ses.glob("trial-*/trial.complete.json"):
        if ".interrupted" in d.parent.name:
            continue
        try:
            rows += int(json.loads(d.read_text(encoding="utf-8")).get("rows", 0))
            trials += 1
        except (OSError, ValueError):
            continue
    return trials, rows


# ---------------------------------------------------------------------------------------------- study.json, study.jsonl
def log_event(out: Path, name: str, **fields: Any) -> None:
    """One line of DIR/study.jsonl (fsynced)."""
    try:
        with open(out / STUDY_EVENTS, "a", encoding="utf-8") as f:
            f.write(json.dumps({"event": name, "at": now_iso(), **fields}) + "\n")
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        raise UserError(f"cannot write {out / STUDY_EVENTS}: {exc.strerror}") from None


def write_manifest(out: Path, info: dict[str, Any]) -> None:
    """DIR/study.json, replaced whole."""
    write_atomic(out / STUDY_JSON, json.dumps(info, indent=1) + "\n")


def manifest_of(
    cfg: SimConfig,
    subjects: list[StudySubject],
    seed: int,
    proto_path: Path,
    vary: Path | None,
    overrides: dict[str, Any],
) -> dict[str, Any]:
    """A new study's study.json (without its row format, start time and status)."""
    return {
        "drivers": len(subjects),
        "seed": seed,
        "protocol": str(proto_path),
        "protocol_sha256": sha256_file(proto_path),
        "vary": None if vary is None else str(vary),
        "vary_sha256": None if vary is None else sha256_file(vary),
        "vary_overrides": overrides,
        "bbw_sim_version": __version__,
        "config_resolved_sha256": hashlib.sha256(json.dumps(cfg.resolved, sort_keys=True).encode()).hexdigest(),
        "config_sha256": cfg.digest,
        "driver_seeding": "SeedSequence(seed).spawn(drivers)[k].generate_state(2, uint64): session seed = "
        "word 0 >> 1, driver index = word 1 % (2^31 - 1) + 1 (bbw_sim/study/subjects.py)",
        "subjects": [{"subject": s.label, "simulated_driver": s.index, "session_seed": s.seed} for s in subjects],
    }


def open_study(out: Path, manifest: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """The study.json of ``out``: a new study's, or the one there when it is the same study (resumed)."""
    p = out / STUDY_JSON
    if p.is_file():
        try:
            old = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise UserError(f"{p} cannot be read ({exc}): not a study folder; choose another --out") from None
        for k in SAME_STUDY_KEYS:
            if old.get(k) != manifest[k]:
                raise UserError(
                    f"{out} holds another study ({k} {old.get(k)!r}, now {manifest[k]!r}); a study is "
                    f"resumed only with the same drivers, seed, protocol, config and --vary: choose "
                    f"another --out"
                )
        return old, True
    if out.exists() and any(out.iterdir()):
        raise UserError(f"{out} is not empty and holds no study ({STUDY_JSON}); choose a new or empty --out")
    return manifest | {"started": now_iso(), "status": STATUS_RUNNING}, False


def prepare_folder(out: Path, info: dict[str, Any], resumed: bool, proto_src: Path, vary: Path | None) -> None:
    """The study's folders, the copies of its protocol and --vary, and study.json (status running)."""
    try:
        (out / SESSIONS).mkdir(parents=True, exist_ok=True)
        (out / STAGING).mkdir(exist_ok=True)
        if not resumed:
            shutil.copyfile(proto_src, out / PROTOCOL_COPY)
            if vary is not None:
                shutil.copyfile(vary, out / VARY_COPY)
    except OSError as exc:
        raise UserError(f"cannot write the study in {out}: {exc.strerror}") from None
    info["status"] = STATUS_RUNNING
    if resumed:
        info.setdefault("resumed", []).append(now_iso())
    write_manifest(out, info)
