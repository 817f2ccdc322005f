"""``bbw-sim study``: a virtual replication, N simulated drivers each through the whole protocol.

Each driver is a simulated subject of :func:`bbw_sim.session.runner.run_session` in simulated
time, with its own traits (leg, reach, reaction time, emergency threshold: drawn by
:mod:`bbw_sim.models.population` from config/driver.yaml's per-driver distributions, which
``--vary`` may override) and its own session seed (the trial order, each trial's seed and
the judgement's perception noise).  Every driver's session is an ordinary session folder, so
``bbw-sim analyze`` and ``bbw-sim replay --check`` work on any of them; then the population
is analysed (:func:`bbw_sim.analysis.sessions.analyze`) and compared with the paper
(:mod:`bbw_sim.analysis.study`).

Seeds.  ``SeedSequence(seed).spawn(N)[k]`` is driver k's: its two 64-bit words give the
session seed (the first, shifted right once: [0, 2^63)) and the driver index (the second,
modulo 2^31 - 1, plus one: never the mean driver 0; a repeat within the study takes
``SeedSequence(seed, spawn_key=(k, j))``, j = 1, 2, ...).  Subject k's seeds do not depend on
N, on the chunking or on the worker that runs it, so the same seed gives byte-identical
summary.csv files however the study runs.

``--out DIR``::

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

Chunks.  The drivers are split into chunks (``--chunk-size`` drivers each) that run
independently: one after the other in this process (``--workers 1``), on this machine's
cores in worker processes (the default: one per core), or on Dask (``--dask local``: a
``dask.distributed`` LocalCluster; ``--dask tcp://HOST:8786``: a running cluster; ``--out``
must then be a folder every worker mounts at the same path).  A worker process that dies
makes its chunk run again (in a new pool; Dask does this by itself when it loses a worker);
a driver cut short is resumed from its last completed trial (``run_session(resume=True)``);
a finished driver is skipped.  Running the same command again resumes a study stopped at any
point (Ctrl-C, kill -9, a lost machine).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import secrets
import shutil
import signal
import socket
import threading
import time
import warnings
from concurrent.futures import FIRST_COMPLETED, CancelledError, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from .. import __version__, console
from ..config import ConfigError, read_yaml, validate
from ..io.files import now_iso, sha256_file, write_atomic
from ..errors import UserError
from ..io.diskspace import MB, free_bytes, margin
from ..io.session import STATUS_COMPLETE, update_participants
from ..analysis.phaseplane import curve_key
from ..io.triallog import fsync_folder
from ..models.population import MAX_DRIVER_INDEX, draw_driver
from ..rt.procstat import usable_cpus
from ..session.protocol import load_protocol, plan, resolve_protocol
from ..trial import COLUMNS, SimConfig
from . import workers as studyworkers

STUDY_JSON, STUDY_EVENTS, PROTOCOL_COPY, VARY_COPY = "study.json", "study.jsonl", "protocol.yaml", "vary.yaml"
SESSIONS, ANALYSIS, STAGING = "sessions", "analysis", ".staging"
TOKEN_FILE = ".study-token"  # what the client wrote: a worker that cannot read it does not share --out
STOP_FILE = ".stop"  # written when the study is stopped (Ctrl-C): a chunk starts no further driver
SESSION_LABEL = "ses-01"  # each driver has one session (bbw_sim/io/session.py numbers them from 01)
STATUS_RUNNING, STATUS_STOPPED, STATUS_COMPLETE_STUDY = "running", "stopped", "complete"
LABEL_MIN_DIGITS = 3  # sub-001 ... (more digits when the study has more drivers)
#: The most drivers of one study.  Our choice: 100 000 drivers of the park2005 protocol are some
#: 30 TB of logs and months of CPU; more is a typo, not a study (the disk check below refuses far less).
MAX_STUDY_DRIVERS = 100_000
#: For the disk estimate (bytes a driver's logs take), measured with the default config: a trial.csv
#: cell with its comma is 8.5 B on average (3 250 858 B for 14 839 rows x 26 columns, emergency-wet);
#: a trial.parquet cell 2.2 B (890 000 B for 15 603 rows x 26 columns, lz4, emergency-wet) ...
TYPICAL_BYTES_PER_VALUE = {"csv": 8.5, "parquet": 2.2}  # B
#: The study's trial rows: Parquet (exact and about ten times cheaper to write and read than CSV;
#: bbw_sim.io.triallog.ROW_FORMATS); --log-format csv for text logs.
DEFAULT_ROW_FORMAT = "parquet"
#: ... and a trial lasts 17.3 s of simulated time on average over the four situations (park2005.yaml's
#: comment, measured with bbw_sim.timebase.simulated.run_trial); a scenario's max_trial_s caps it.
TYPICAL_TRIAL_S = 17.3  # s
TRIAL_FILES_BYTES = 16 * 1024  # B, a trial's trial.jsonl (with the resolved config) and completion marker
SESSION_FILES_BYTES = 64 * 1024  # B, a session's session.json, session.jsonl, summary.csv, columns.json
#: Progress: how often the folders are looked at for finished trials (s); a wait on the workers
#: wakes this often too.
POLL_S = 0.5  # s
DASK_CONNECT_TIMEOUT_S = 3.0  # s, an unreachable --dask address is refused after this long
#: Dask re-runs a chunk whose task failed this many times (a lost worker is re-run by Dask itself,
#: up to its distributed.scheduler.allowed-failures).
DASK_RETRIES = 2
#: Fig. 12's curves the drivers' sessions hand back are kept for the analysis up to this many bytes
#: (about 1.5 MB a park2005 driver: 340 drivers); the analysis reads the other trials' logs again.
KNOWN_CURVES_MAX_BYTES = 512 * MB  # B
MAX_POOL_RESTARTS = 3  # a pool whose worker process died is rebuilt this many times, then the study stops
DASK_ADDRESS = re.compile(r"(?:tcp|tls|ucx|inproc)://\S+")
EXIT_STOPPED = 130  # a signal stopped the study (resumable), as a session


# ---------------------------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class StudySubject:
    """One simulated subject of the study: its label, population index and session seed."""

    position: int  # 0.. in the study
    label: str  # the subject label: sub-<label>
    index: int  # bbw_sim.models.population: its traits
    seed: int  # its session's seed: trial order, trial seeds, perception noise


def subjects_of(seed: int, n: int) -> list[StudySubject]:
    """The study's subjects (see the module's docstring): the same for the same seed whatever N is."""
    width = max(LABEL_MIN_DIGITS, len(str(n)))
    out: list[StudySubject] = []
    used: set[int] = set()
    for k, child in enumerate(np.random.SeedSequence(seed).spawn(n)):
        j, words = 0, child.generate_state(2, np.uint64)
        while int(words[1]) % MAX_DRIVER_INDEX + 1 in used:
            j += 1
            words = np.random.SeedSequence(seed, spawn_key=(k, j)).generate_state(2, np.uint64)
        index = int(words[1]) % MAX_DRIVER_INDEX + 1
        used.add(index)
        out.append(StudySubject(k, f"{k + 1:0{width}d}", index, int(words[0]) >> 1))
    return out


# ---------------------------------------------------------------------------------------------- --vary
def _merge(base: Any, over: Any, where: str, path: Path) -> Any:
    """``over`` merged into ``base`` (mappings key by key, anything else replaced); a key ``base``
    does not have is refused, naming its path."""
    if not isinstance(over, dict):
        return over
    if base is None:
        return over  # an optional part that was not set: the schema checks what comes
    if not isinstance(base, dict):
        raise UserError(f"--vary {path}: '{where}' is a value ({base!r}), not a mapping of keys")
    out = dict(base)
    for k, v in over.items():
        if k not in base:
            known = ", ".join(map(str, base))
            raise UserError(f"--vary {path}: unknown key '{where}.{k}' (known under '{where}': {known})")
        out[k] = _merge(base[k], v, f"{where}.{k}", path)
    return out


def apply_vary(cfg: SimConfig, path: Path) -> tuple[SimConfig, dict[str, Any]]:
    """``cfg`` with the overrides of the --vary YAML ``path`` (a mapping of config parts: driver,
    pedal, vehicle, ...; each a partial copy of that file).  Every part that changes is validated
    again by its schema (one ConfigError line naming the file and the key); an unknown key is one
    line naming its path.  Returns the new config and the overrides as read."""
    raw = read_yaml(path)
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise UserError(f"--vary {path}: must hold a mapping of config parts (driver, pedal, vehicle, ...)")
    parts: dict[str, Any] = {}
    for part, over in raw.items():
        current = getattr(cfg, str(part), None) if part in cfg.resolved and part != "rig" else None
        if current is None:
            known = ", ".join(k for k in cfg.resolved if k != "rig")
            raise UserError(f"--vary {path}: unknown key '{part}' (known: {known})")
        merged = _merge(current.model_dump(by_alias=True), over, str(part), path)
        try:
            parts[part] = validate(type(current), merged, path)
        except ConfigError as exc:
            raise ConfigError(path, f"{part}.{exc.key}", exc.value, exc.allowed) from None
    new = replace(cfg, **parts)
    for name, sit in new.scenario.situations.items():
        if sit.road not in new.vehicle.surfaces:
            raise ConfigError(path, f"scenario.situations.{name}.road", sit.road,
                              f"not a surface of vehicle; known: {', '.join(sorted(new.vehicle.surfaces))}")
    return new, raw


# ---------------------------------------------------------------------------------------------- disk
def driver_log_bytes(cfg: SimConfig, trials: int, row_format: str = DEFAULT_ROW_FORMAT) -> int:
    """B, the estimated logs of one driver's session of ``trials`` trials (typical, not a bound: each
    trial still checks for room for its worst case before it starts)."""
    trial_s = min(TYPICAL_TRIAL_S, cfg.scenario.max_trial_s)
    per_trial = (len(COLUMNS) * TYPICAL_BYTES_PER_VALUE[row_format] * (cfg.control_rate_hz * trial_s + 1)
                 + TRIAL_FILES_BYTES)
    return int(trials * per_trial + SESSION_FILES_BYTES)


def check_disk(out: Path, cfg: SimConfig, trials: int, drivers_left: int, drivers: int,
               row_format: str = DEFAULT_ROW_FORMAT) -> int:
    """Refuse, in one line, a study whose logs (estimated) do not fit on the disk of ``out`` (times the
    free-space margin, bbw_sim.io.diskspace); the estimate in bytes."""
    need = driver_log_bytes(cfg, trials, row_format) * drivers_left
    m = margin()
    if m == 0:
        return need
    try:
        free = free_bytes(out)
    except OSError as exc:
        raise UserError(f"cannot see the free space for {out}: {exc.strerror}") from None
    if need * m > free:
        raise UserError(f"a study of {drivers} drivers x {trials} trials writes about {_size(need)} of logs "
                        f"({drivers_left} drivers to run, x{m:g} margin: {_size(need * m)}); {out} has "
                        f"{_size(free)} free: choose fewer drivers or another --out")
    return need


def _size(b: float) -> str:
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", MB)):
        if b >= f:
            return f"{b / f:.1f} {unit}"
    return f"{b / 1e3:.0f} kB"


# ---------------------------------------------------------------------------------------------- files
def _event(out: Path, name: str, **fields: Any) -> None:
    try:
        with open(out / STUDY_EVENTS, "a", encoding="utf-8") as f:
            f.write(json.dumps({"event": name, "at": now_iso(), **fields}) + "\n")
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        raise UserError(f"cannot write {out / STUDY_EVENTS}: {exc.strerror}") from None


def _status(ses: Path) -> str | None:
    try:
        return json.loads((ses / "session.json").read_text(encoding="utf-8")).get("status")
    except (OSError, ValueError):
        return None


def final_session(out: Path, label: str) -> Path:
    return out / SESSIONS / f"sub-{label}" / SESSION_LABEL


def finished(out: Path, d: StudySubject) -> bool:
    return _status(final_session(out, d.label)) == STATUS_COMPLETE


# ---------------------------------------------------------------------------------------------- one chunk
@dataclass(frozen=True)
class ChunkJob:
    """What a worker needs to run some drivers: everything by value but --out (a shared folder)."""

    cfg: SimConfig
    out: str
    protocol: str  # DIR/protocol.yaml
    token: str
    drivers: tuple[StudySubject, ...]
    row_format: str = DEFAULT_ROW_FORMAT


@dataclass
class DriverResult:
    label: str
    status: str  # done, skipped, stopped, error
    trials: int = 0
    steps: int = 0  # trial-steps (control ticks) logged by this run
    cpu_s: float = 0.0  # s, CPU time of the process while it ran the session (its thread and the closing one)
    wall_s: float = 0.0
    host: str = ""
    error: str = ""
    #: Fig. 12's curves of the emergency trials this run scored (trial folder -> (n, 2) array:
    #: bbw_sim.analysis.phaseplane.fig12_curve): the analysis need not read those logs again
    curves: dict[str, Any] = field(default_factory=dict)


_CHUNK_LOCK = threading.Lock()  # one chunk at a time in a Dask worker process


@contextlib.contextmanager
def _one_chunk_at_a_time() -> Iterator[None]:
    """A Dask worker runs tasks in its own threads: the lock runs one chunk at a time in a worker
    process (start Dask workers with ``--nthreads 1``).  run_session sets its stop-signal handlers
    only on a main thread, so a session in such a thread leaves the worker's own handling alone."""
    if threading.current_thread() is threading.main_thread():
        yield
        return
    with _CHUNK_LOCK:
        yield


@contextlib.contextmanager
def quiet_output() -> Iterator[None]:
    """A session's own lines (its end line, its warnings) go nowhere: the study reports each driver."""
    with open(os.devnull, "w") as null, contextlib.redirect_stdout(null), contextlib.redirect_stderr(null):
        yield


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


def _run_driver(job: ChunkJob, d: StudySubject) -> DriverResult:
    from ..analysis.phaseplane import fig12_curve
    from ..session.runner import run_session

    out = Path(job.out)
    host = socket.gethostname()
    if finished(out, d):
        return DriverResult(d.label, "skipped", host=host)
    root = out / STAGING / d.label
    ses = root / f"sub-{d.label}" / SESSION_LABEL
    status = _status(ses)
    if status is None and root.exists():
        shutil.rmtree(root)  # begun, but no session.json yet: nothing of it counts
    before = logged_rows(ses)[1] if status is not None else 0
    wall0, cpu0 = time.monotonic(), time.process_time()  # the process's: the session and its closing thread
    curves: dict[str, Any] = {}

    def keep_curve(row: dict[str, Any], pp: Any) -> None:
        if row["lead_event"] == "emergency":
            curves[row["folder"]] = fig12_curve(pp)

    if status != STATUS_COMPLETE:
        rc = run_session(job.cfg, subject=d.label, protocol=job.protocol, out=root, seed=d.seed,
                         resume=status is not None, driver=d.index, quiet=True, row_format=job.row_format,
                         on_trial=keep_curve)
        if rc != 0:
            return DriverResult(d.label, "stopped", host=host)
    trials, rows = logged_rows(ses)
    target = out / SESSIONS / f"sub-{d.label}"
    os.replace(root / f"sub-{d.label}", target)  # the driver is finished from here on
    fsync_folder(target.parent)
    shutil.rmtree(root, ignore_errors=True)
    return DriverResult(d.label, "done", trials, rows - before, time.process_time() - cpu0,
                        time.monotonic() - wall0, host, curves=curves)


@contextlib.contextmanager
def _small_pages() -> Iterator[None]:
    """numpy asks the kernel for transparent huge pages for every array of 4 MB or more (madvise:
    ``NUMPY_MADVISE_HUGEPAGE``).  A trial's column array is 12.5 MB (60 s at 1 kHz, 26 columns), of
    which a 17 s trial writes 3.6 MB spread over the whole span (one stretch per column), so every trial
    has the kernel zero the whole span afresh, 2 MB at a time (the kernel's clear_page shows in a
    profile of a study; far less with this off).  The drivers run with it off; numpy's setting is
    restored after (this process may be a test's, or a Dask worker's)."""
    from numpy._core import multiarray

    setter = getattr(multiarray, "_set_madvise_hugepage", None)
    before = setter(False) if setter is not None else None
    try:
        yield
    finally:
        if setter is not None:
            setter(before)


def run_chunk(job: ChunkJob) -> list[DriverResult]:
    """Run a chunk's drivers one after the other (in a worker process, a Dask worker's thread or this
    process).  A user error (a full disk, a folder the worker cannot see) is a result, not an exception:
    it is not retried elsewhere; a lost worker is."""
    results: list[DriverResult] = []
    out = Path(job.out)
    try:
        token = (out / TOKEN_FILE).read_text(encoding="ascii").strip()
    except OSError:
        token = None
    if token != job.token:
        return [DriverResult(d.label, "error", host=socket.gethostname(),
                             error=f"worker {socket.gethostname()} does not see the study's --out {out} (its token "
                                   f"is not there): on a cluster --out must be a folder every worker mounts at "
                                   f"the same path") for d in job.drivers]
    with _one_chunk_at_a_time(), quiet_output(), _small_pages():  # in that order: the lock first, in a Dask thread
        for d in job.drivers:
            if (out / STOP_FILE).exists():
                results.append(DriverResult(d.label, "stopped", host=socket.gethostname()))
                break
            try:
                r = _run_driver(job, d)
            except UserError as exc:
                r = DriverResult(d.label, "error", host=socket.gethostname(), error=str(exc))
            results.append(r)
            if r.status in ("stopped", "error"):
                break
    return results


# ---------------------------------------------------------------------------------------------- where chunks run
def _pool_worker_init(parent: int) -> None:
    """A pool's worker process ends when the study's process dies (kill -9 included), so no orphan
    goes on writing a driver that a resumed study runs again: it dies with its parent, which is the
    study's process or the worker server (itself dying with the study's process)."""
    parent = studyworkers.server_pid() or parent
    studyworkers.die_with_parent()
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches a session through its own handler


Report = Callable[[list[DriverResult]], None]


def _request_stop(jobs: Sequence[ChunkJob]) -> None:
    """Ctrl-C: the chunks already handed out start no further driver (the running ones end their trial
    when the signal reached them, their driver otherwise)."""
    if jobs:
        with contextlib.suppress(OSError):
            (Path(jobs[0].out) / STOP_FILE).touch()


def _run_inline(jobs: Sequence[ChunkJob], report: Report) -> None:
    for job in jobs:
        rs = run_chunk(job)
        report(rs)
        if any(r.status in ("stopped", "error") for r in rs):
            return


_PREFETCH: list[threading.Thread] = []


def _prefetch_analysis() -> None:
    """Import what the analysis needs (matplotlib, scipy.stats: about 1 s) in a thread of this process,
    once, while a core would idle (the workers' server warming up, or the last driver running on the
    other core); the analysis then starts at once."""
    if _PREFETCH:
        return

    def load() -> None:
        try:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot  # noqa: F401
            import scipy.stats  # noqa: F401

            from ..analysis import sessions, study, table1  # noqa: F401
        except Exception:  # noqa: BLE001 - only a head start: the analysis imports (and reports) them again
            pass

    t = threading.Thread(target=load, name="study-analysis-imports", daemon=True)
    _PREFETCH.append(t)
    t.start()


def _submitted(ctx: Any, workers: int, jobs: Sequence[ChunkJob]) -> tuple[ProcessPoolExecutor, dict[Future, ChunkJob]]:
    """A pool of ``workers`` processes made with ``ctx``, and its futures of ``jobs``; a pool whose workers
    could not be made is shut down before the error propagates."""
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_pool_worker_init,
                             initargs=(os.getpid(),))
    try:
        return ex, {ex.submit(run_chunk, j): j for j in jobs}
    except BaseException:
        ex.shutdown(wait=True, cancel_futures=True)
        raise


def _run_pool(jobs: Sequence[ChunkJob], workers: int, report: Report) -> None:
    """The chunks on ``workers`` processes of this machine.  A worker process that dies breaks the pool:
    a new one runs the chunks not yet reported (their drivers resume), up to MAX_POOL_RESTARTS times."""
    left = list(jobs)
    for _attempt in range(MAX_POOL_RESTARTS + 1):
        ctx = studyworkers.context()
        forked = ctx.get_start_method() == "forkserver"
        if forked:
            _prefetch_analysis()  # the first submit waits for the server's warm-up (on one core): this core is free
        try:
            ex, futures = _submitted(ctx, workers, left)
        except (OSError, EOFError) as exc:  # (a submit forks the workers) the server died before it could
            if not forked:
                raise
            studyworkers.failed()
            console.warn(f"the workers' server failed ({type(exc).__name__}: {exc}); the workers start on their own")
            ex, futures = _submitted(studyworkers.context(), workers, left)
        reported: list[ChunkJob] = []
        broken = stop = False
        try:
            pending = set(futures)
            while pending:
                done, pending = wait(pending, timeout=POLL_S, return_when=FIRST_COMPLETED)
                if 0 < len(pending) < workers:
                    _prefetch_analysis()  # a core is free from here on: the analysis's imports go there
                for f in done:
                    try:
                        rs = f.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    except CancelledError:
                        continue
                    reported.append(futures[f])
                    report(rs)
                    if not stop and any(r.status in ("stopped", "error") for r in rs):
                        stop = True  # the others end their driver; no further driver starts
                        _request_stop(left)
                        for p in pending:
                            p.cancel()
        except BaseException:
            _request_stop(left)
            ex.shutdown(wait=True, cancel_futures=True)  # Ctrl-C: the running drivers end their trial
            raise
        left = [j for j in left if j not in reported]
        if not broken:  # every future is done: the idle workers exit (0.5 s) while the analysis runs
            ex.shutdown(wait=False)
            return
        ex.shutdown(wait=True, cancel_futures=True)
        if not left or stop:
            return
        console.warn(f"a worker process died; the chunks not finished (drivers "
                     f"{', '.join(d.label for j in left for d in j.drivers)}) run again in a new pool")
    raise UserError(f"worker processes died {MAX_POOL_RESTARTS + 1} times; the finished drivers are kept: "
                    f"run the same command again to go on")


def _dask_client(address: str, workers: int) -> tuple[Any, Any]:
    """A Dask client on a new LocalCluster (``local``) or on the scheduler at ``address``; refused in
    one line when distributed is missing or the scheduler does not answer in DASK_CONNECT_TIMEOUT_S."""
    import logging

    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UserError("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
    quiet = logging.getLogger("distributed")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)
    try:
        if address == "local":
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.ERROR)
            return Client(cluster), cluster
        return Client(address, timeout=DASK_CONNECT_TIMEOUT_S), None
    except (OSError, TimeoutError) as exc:
        raise UserError(f"--dask {address}: no Dask scheduler answers there within {DASK_CONNECT_TIMEOUT_S:g} s "
                        f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__}); start one with "
                        f"'dask scheduler' (README 'A study on a Dask cluster')") from None
    finally:
        quiet.setLevel(level)


def _run_dask(jobs: Sequence[ChunkJob], client: Any, report: Report) -> None:
    """The chunks as Dask tasks (a task that raises is retried DASK_RETRIES times; a chunk whose worker
    is lost is re-run by the scheduler)."""
    from distributed import as_completed

    futures = [client.submit(run_chunk, j, pure=False, retries=DASK_RETRIES, key=f"bbw-study-{j.token}-{i}")
               for i, j in enumerate(jobs)]
    try:
        for f in as_completed(futures):
            try:
                rs = f.result()
            except Exception as exc:  # KilledWorker (a chunk's worker lost too often), or a bug
                raise UserError(f"a chunk failed on the Dask cluster: {type(exc).__name__}: "
                                f"{str(exc).splitlines()[0] if str(exc) else ''}; the finished drivers are "
                                f"kept: run the same command again to go on") from None
            report(rs)
            if any(r.status in ("stopped", "error") for r in rs):
                _request_stop(jobs)  # a chunk still running starts no further driver
                client.cancel(futures)
                return
    except BaseException:
        _request_stop(jobs)
        client.cancel(futures)
        raise


# ---------------------------------------------------------------------------------------------- progress
class _Watch:
    """Counts the finished trials (their completion markers) of the drivers, finished or running, every
    POLL_S in its own thread, and shows drivers and trials done, trial-steps per second and time left."""

    def __init__(self, out: Path, bar: Any) -> None:
        self.out, self.bar = out, bar
        self.final: dict[str, tuple[int, int]] = {}  # label -> (trials, rows) of a finished driver
        self.running: dict[str, tuple[int, int]] = {}  # label -> (trials, rows) so far
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="study-progress", daemon=True)
        self.t0 = time.monotonic()
        self.rows0 = self._count()

    @staticmethod
    def _labels(folder: Path, prefix: str) -> list[str]:
        try:
            return [e.name[len(prefix):] for e in os.scandir(folder) if e.name.startswith(prefix) and e.is_dir()]
        except OSError:
            return []

    def _count(self) -> int:
        for label in self._labels(self.out / SESSIONS, "sub-"):
            if label not in self.final and _status(final_session(self.out, label)) == STATUS_COMPLETE:
                self.final[label] = logged_rows(final_session(self.out, label))
                self.running.pop(label, None)
        for label in self._labels(self.out / STAGING, ""):
            if label not in self.final:
                self.running[label] = logged_rows(self.out / STAGING / label / f"sub-{label}" / SESSION_LABEL)
        return sum(r for _t, r in self.final.values()) + sum(r for _t, r in self.running.values())

    def poll(self) -> None:
        rows = self._count()
        elapsed = time.monotonic() - self.t0
        rate = (rows - self.rows0) / elapsed if elapsed > 0 else 0.0
        trials = sum(t for t, _r in self.final.values()) + sum(t for t, _r in self.running.values())
        self.bar.update(len(self.final), trials, rate)

    def _loop(self) -> None:
        while not self._stop.wait(POLL_S):
            try:
                self.poll()
            except OSError:
                continue

    def __enter__(self) -> "_Watch":
        self.poll()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.poll()


# ---------------------------------------------------------------------------------------------- the study
@dataclass
class StudyReport:
    """What a study run did (``bbw-sim study`` prints it; the benchmark reads it)."""

    out: Path
    drivers: int
    trials_per_driver: int
    ran: int = 0  # drivers run (to the end) by this call
    skipped: int = 0  # drivers finished before
    steps: int = 0  # trial-steps logged by this call
    cpu_s: float = 0.0  # s, CPU time of the sessions run by this call (all workers)
    drivers_wall_s: float = 0.0  # s, from the first chunk to the last driver
    analysis_wall_s: float = 0.0
    workers: int = 1
    where: str = "in-process"
    status: str = STATUS_RUNNING
    errors: list[str] = field(default_factory=list)
    effects: list[Any] = field(default_factory=list)
    analysis: Path | None = None
    log_bytes_estimate: int = 0
    finished: int = 0  # drivers finished in all, after this call
    #: Fig. 12's curves from the sessions this call ran (bbw_sim.analysis.phaseplane.KnownCurves)
    curves: dict[tuple[str, str], Any] = field(default_factory=dict)
    curves_bytes: int = 0


def _manifest(cfg: SimConfig, drivers: list[StudySubject], seed: int, proto_path: Path, vary: Path | None,
              overrides: dict[str, Any]) -> dict[str, Any]:
    return {"drivers": len(drivers), "seed": seed, "protocol": str(proto_path), "protocol_sha256": sha256_file(proto_path),
            "vary": None if vary is None else str(vary), "vary_sha256": None if vary is None else sha256_file(vary),
            "vary_overrides": overrides, "bbw_sim_version": __version__,
            "config_resolved_sha256": hashlib.sha256(json.dumps(cfg.resolved, sort_keys=True).encode()).hexdigest(),
            "config_sha256": cfg.digest,
            "driver_seeding": "SeedSequence(seed).spawn(drivers)[k].generate_state(2, uint64): session seed = "
                              "word 0 >> 1, driver index = word 1 % (2^31 - 1) + 1 (bbw_sim/study/runner.py)",
            "subjects": [{"subject": d.label, "simulated_driver": d.index, "session_seed": d.seed} for d in drivers]}


SAME_STUDY_KEYS = ("drivers", "seed", "protocol_sha256", "config_resolved_sha256", "bbw_sim_version", "row_format")


def _open_study(out: Path, manifest: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """The study.json of ``out``: a new study's, or the one there when it is the same study (resumed)."""
    p = out / STUDY_JSON
    if p.is_file():
        try:
            old = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise UserError(f"{p} cannot be read ({exc}): not a study folder; choose another --out") from None
        for k in SAME_STUDY_KEYS:
            if old.get(k) != manifest[k]:
                raise UserError(f"{out} holds another study ({k} {old.get(k)!r}, now {manifest[k]!r}); a study is "
                                f"resumed only with the same drivers, seed, protocol, config and --vary: choose "
                                f"another --out")
        return old, True
    if out.exists() and any(out.iterdir()):
        raise UserError(f"{out} is not empty and holds no study ({STUDY_JSON}); choose a new or empty --out")
    return manifest | {"started": now_iso(), "status": STATUS_RUNNING}, False


def start_workers(workers: int | None, dask: str | None) -> None:
    """Start the server the pool's worker processes are forked from (:mod:`.studyworkers`) if the study
    will have a pool (no Dask, more than one worker), as early as can be: it warms up on a core of its own."""
    if dask is None and (usable_cpus() if workers is None else workers) > 1:
        studyworkers.start()


def study(cfg: SimConfig, *, drivers: int, seed: int, out: Path, protocol: str = "park2005",
          vary: Path | None = None, dask: str | None = None, workers: int | None = None, chunk_size: int = 1,
          quiet: bool = False, analyse: bool = True, row_format: str = DEFAULT_ROW_FORMAT) -> StudyReport:
    """Run (or resume) the study; see the module's docstring.  Refusals are one UserError line.
    ``row_format``: the trials' rows as trial.parquet (the default) or trial.csv."""
    if row_format not in TYPICAL_BYTES_PER_VALUE:
        raise UserError(f"--log-format {row_format!r}: one of {', '.join(TYPICAL_BYTES_PER_VALUE)}")
    if drivers < 1:
        raise UserError(f"--drivers {drivers}: a study needs at least 1 driver")
    if drivers > MAX_STUDY_DRIVERS:
        raise UserError(f"--drivers {drivers}: at most {MAX_STUDY_DRIVERS} drivers in one study")
    if chunk_size < 1:
        raise UserError(f"--chunk-size {chunk_size}: a chunk holds at least 1 driver")
    workers = usable_cpus() if workers is None else workers
    if workers < 1:
        raise UserError(f"--workers {workers}: at least 1")
    start_workers(workers, dask)  # (the CLI has started them already) they warm up during the set-up below
    if dask is not None and dask != "local" and not DASK_ADDRESS.fullmatch(dask):
        raise UserError(f"--dask {dask!r}: 'local' (a LocalCluster on this machine) or a scheduler address such as "
                        f"tcp://HOST:8786")
    overrides: dict[str, Any] = {}
    if vary is not None:
        cfg, overrides = apply_vary(cfg, vary)
    proto_src = resolve_protocol(protocol)
    proto = load_protocol(proto_src, cfg)
    trials = len(plan(proto, 0))
    out = Path(out)
    if not (out / STUDY_JSON).is_file():
        check_disk(out, cfg, trials, drivers, drivers, row_format)  # before anything is drawn or written
    people = subjects_of(seed, drivers)
    info, resumed = _open_study(out, _manifest(cfg, people, seed, proto_src, vary, overrides) | {"row_format": row_format})
    left = [d for d in people if not finished(out, d)]
    where = f"Dask {dask}" if dask is not None else "in-process" if workers == 1 else f"{workers} worker processes"
    rep = StudyReport(out, drivers, trials, workers=workers, where=where, skipped=drivers - len(left))
    rep.log_bytes_estimate = check_disk(out, cfg, trials, len(left), drivers, row_format)
    client = _dask_client(dask, workers) if dask is not None and left else None  # refused before any write
    try:
        _prepare(out, info, resumed, proto_src, vary)
        token = secrets.token_hex(8)
        write_atomic(out / TOKEN_FILE, token + "\n")
        (out / STOP_FILE).unlink(missing_ok=True)
        _event(out, "resume" if resumed else "start", drivers=drivers, seed=seed, left=len(left), where=where)
        _ = (cfg.digest, cfg.resolved)  # computed here: a worker elsewhere reads no config file
        jobs = [ChunkJob(cfg, str(out), str(out / PROTOCOL_COPY), token, tuple(left[i:i + chunk_size]), row_format)
                for i in range(0, len(left), chunk_size)]
        stopped = _run(out, cfg, people, jobs, rep, client, workers, quiet)
    finally:
        if client is not None:
            client[0].close()
            if client[1] is not None:
                client[1].close()
    rep.finished = sum(1 for d in people if finished(out, d))
    if rep.errors or stopped or rep.finished < drivers:
        rep.status = STATUS_STOPPED
        info["status"] = STATUS_STOPPED
        write_atomic(out / STUDY_JSON, json.dumps(info, indent=1) + "\n")
        _event(out, "end", status=STATUS_STOPPED, errors=rep.errors)
        if rep.errors:
            raise UserError(f"{rep.errors[0]} (the finished drivers are kept; run the same command again to go on)")
        return rep
    shutil.rmtree(out / STAGING, ignore_errors=True)
    if analyse:
        a0 = time.monotonic()
        rep.analysis, rep.effects = _analyse(out, drivers, rep.curves)
        rep.analysis_wall_s = time.monotonic() - a0
        _event(out, "analysis", folder=str(rep.analysis), wall_s=round(rep.analysis_wall_s, 3))
    rep.status = STATUS_COMPLETE_STUDY
    info["status"] = STATUS_COMPLETE_STUDY
    info["ended"] = now_iso()
    write_atomic(out / STUDY_JSON, json.dumps(info, indent=1) + "\n")
    _event(out, "end", status=STATUS_COMPLETE_STUDY)
    return rep


def _prepare(out: Path, info: dict[str, Any], resumed: bool, proto_src: Path, vary: Path | None) -> None:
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
    write_atomic(out / STUDY_JSON, json.dumps(info, indent=1) + "\n")


def _run(out: Path, cfg: SimConfig, people: Sequence[StudySubject], jobs: Sequence[ChunkJob], rep: StudyReport,
         client: tuple[Any, Any] | None, workers: int, quiet: bool) -> bool:
    """Run the chunks where they go, with the progress display; True if a signal stopped the study."""
    by_label = {d.label: d for d in people}
    recorded: set[str] = set()
    stopped = False

    def participant(d: StudySubject) -> None:
        """participants.tsv is this process's alone (the workers never write it)."""
        traits = {k: v for k, v in draw_driver(cfg.driver, d.index).as_dict().items() if k != "driver"}
        update_participants(out / SESSIONS, d.label, {"simulated_driver": d.index, "session_seed": d.seed} | traits)
        recorded.add(d.label)

    def keep_curves(r: DriverResult) -> None:
        size = sum(c.nbytes for c in r.curves.values())
        if rep.curves_bytes + size > KNOWN_CURVES_MAX_BYTES:
            return
        rep.curves_bytes += size
        ses = final_session(out, r.label)
        rep.curves.update({curve_key(ses, folder): c for folder, c in r.curves.items()})

    bar = console.StudyProgress(rep.drivers, rep.drivers * rep.trials_per_driver, quiet=quiet)

    def report(rs: list[DriverResult]) -> None:
        nonlocal stopped
        for r in rs:
            if r.status == "done":
                rep.ran += 1
                rep.steps += r.steps
                rep.cpu_s += r.cpu_s
                keep_curves(r)
                participant(by_label[r.label])
                _event(out, "driver", subject=r.label, status="done", trials=r.trials, steps=r.steps,
                       cpu_s=round(r.cpu_s, 3), wall_s=round(r.wall_s, 3), host=r.host)
                bar.line(f"  sub-{r.label} (driver {by_label[r.label].index}) done: {r.trials} trials, "
                         f"{r.steps / max(r.wall_s, 1e-9):,.0f} trial-steps/s ({r.host})")
            elif r.status == "stopped":
                stopped = True
            elif r.status == "error":
                rep.errors.append(f"sub-{r.label}: {r.error}")

    wall0 = time.monotonic()
    try:
        with bar, _Watch(out, bar):
            if rep.skipped:
                to_run = {d.label for job in jobs for d in job.drivers}
                for d in people:
                    if d.label not in to_run:
                        _event(out, "driver", subject=d.label, status="skipped")
                bar.line(f"  {rep.skipped} finished driver(s) skipped: the study goes on where it stopped")
            if client is not None:
                _run_dask(jobs, client[0], report)
            elif workers == 1:
                _run_inline(jobs, report)
            else:
                _run_pool(jobs, workers, report)
    except KeyboardInterrupt:
        stopped = True
    rep.drivers_wall_s = time.monotonic() - wall0
    for d in people:
        if d.label not in recorded and finished(out, d):
            participant(d)
    return stopped


def _analyse(out: Path, drivers: int, known: dict[tuple[str, str], Any] | None = None) -> tuple[Path, list[Any]]:
    """Table 1, Figs. 12-14 and the report of every session, then the comparison with the paper, into
    DIR/analysis (written beside it first, renamed when whole: an analysis cut short is redone).
    ``known``: Fig. 12's curves the sessions handed back (the other trials' logs are read)."""
    from ..analysis.sessions import analyze
    from ..analysis.study import compare_with_paper, write_comparison
    from ..analysis.table1 import table1

    final = out / ANALYSIS
    if (final / "report.html").is_file():
        shutil.rmtree(out / f".{ANALYSIS}.partial", ignore_errors=True)
        return final, []
    partial = out / f".{ANALYSIS}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    with warnings.catch_warnings():  # scipy on samples that are all alike (every reach to the end stop): p is nan
        warnings.simplefilter("ignore", RuntimeWarning)
        _, a = analyze([out / SESSIONS], partial, known)
        em = [t for t in a.trials if t["lead_event"] == "emergency" and math.isfinite(t["peak_stroke_m"])]  # Table 1's trials, as analyze's
        effects = compare_with_paper(a.trials, table1(em))
    for p in a.problems:
        console.warn(f"not read: {p}")
    try:
        write_comparison(effects, partial, drivers)
        os.replace(partial, final)
    except OSError as exc:
        raise UserError(f"cannot write the analysis in {final}: {exc.strerror}") from None
    return final, effects


def run_study(cfg: SimConfig, *, drivers: int, seed: int, out: Path, protocol: str = "park2005",
              vary: Path | None = None, dask: str | None = None, workers: int | None = None, chunk_size: int = 1,
              quiet: bool = False, row_format: str = DEFAULT_ROW_FORMAT) -> int:
    """``bbw-sim study``: run the study and print what it did; exit status 0, or 130 when stopped."""
    rep = study(cfg, drivers=drivers, seed=seed, out=out, protocol=protocol, vary=vary, dask=dask, workers=workers,
                chunk_size=chunk_size, quiet=quiet, row_format=row_format)
    rate = rep.steps / rep.drivers_wall_s if rep.drivers_wall_s > 0 else 0.0
    ran = (f"{rep.ran} driver(s) run ({rep.steps:,} trial-steps in {rep.drivers_wall_s:.1f} s wall, {rate:,.0f} "
           f"trial-steps/s, {rep.cpu_s:.1f} s CPU; {rep.where})")
    if rep.status != STATUS_COMPLETE_STUDY:
        console.warn(f"study stopped: {rep.finished} of {rep.drivers} drivers finished (this run: {ran}); they are "
                     f"in {out / SESSIONS}: run the same command again to go on")
        return EXIT_STOPPED
    console.info(f"study complete: {rep.drivers} drivers x {rep.trials_per_driver} trials in {out / SESSIONS}; "
                 f"this run: {ran}" + (f", {rep.skipped} finished before" if rep.skipped else ""))
    if rep.analysis is not None:
        console.info(f"analysis ({rep.analysis_wall_s:.1f} s): {rep.analysis}: table1.csv, table1.md, fig12-14 PNGs, "
                     f"report.html, comparison.md")
    if rep.effects:
        from ..analysis.study import tally

        console.comparison_table(f"against the paper ({rep.analysis / 'comparison.md'}): {tally(rep.effects)}",
                                 [(e.name, e.ours, e.paper, e.verdict) for e in rep.effects])
    return 0
