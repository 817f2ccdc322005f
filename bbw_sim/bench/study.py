"""``make bench-study``: how fast a virtual study runs, and where a trial's time goes.

``python -m bbw_sim.bench.study [--drivers 16] [--one-core-drivers 2] [--protocol park2005]``
prints, on this machine as it is (the load average is printed with the figures: a busy
machine is slower, and nothing here is a timed test):

1. **one trial alone**, as ``bbw-sim trial`` runs it in simulated time (``run_logged_trial``:
   the core, the log): trial-steps per second, wall and CPU, over the four situations;
2. **the split of a trial's CPU time** without a profiler: the core alone (``run_trial``,
   no log), plus the log, plus what a session does after each trial (the log read back,
   the simulated subject's judgement, Table 1's characteristics);
3. **one driver's session under cProfile**: the share of each part (core tick, log rows,
   log close with fsync and SHA-256, read-back, judgement, phase plane, the rest), and the
   analysis of the one-core study under cProfile (logs read for Fig. 12, plotting, statistics);
4. **the study on one core** (``--one-core-drivers`` drivers, in-process, the process held to
   one CPU: the session and the thread closing its trials share it) and **on every
   core** (``--drivers`` drivers, one worker process per core): trial-steps per second and
   the wall time, against the target (16 drivers in 20 s on 2 cores).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .. import console
from ..config import load_config
from ..errors import EXIT_USER_ERROR, UserError
from ..io.triallog import CSV_ROWS, ROW_WRITERS
from ..rt.procstat import usable_cpus
from ..trial import SimConfig, TrialSpec

#: The target: this many drivers through the whole protocol ...
TARGET_DRIVERS = 16
#: ... in at most this long on a 2-core machine, with the per-trial logs written.
TARGET_WALL_S = 20.0  # s
SITUATIONS = ("gentle-dry", "gentle-wet", "emergency-dry", "emergency-wet")
BENCH_MODEL = 4  # the model of the single trials (softening on a wet/icy road: every part of the core works)
BENCH_DRIVER = 1  # a drawn driver (not the mean driver 0)
BENCH_SEED = 12  # the seed of the bench's single trials and studies
US_PER_S = 1e6
#: cProfile entry points of a session's parts: (file ending, function) -> part.  A part's time is the
#: largest cumulative time among its entries of one name (a nested call of the same name is not counted twice).
PARTS: dict[tuple[str, str], str] = {
    ("trial/core.py", "tick"): "core tick (trial/, models/)",
    ("trial/plant.py", "tick"): "core tick (trial/, models/)",
    ("trial/core.py", "cue"): "core tick (trial/, models/)",
    ("trial/plant.py", "see"): "core tick (trial/, models/)",
    ("trial/fastloop.py", "run_compiled"): "core tick (trial/, models/)",
    ("io/rows_csv.py", "row"): "log rows (printf formatting, buffered write)",
    ("io/rows_csv.py", "block"): "log rows (printf formatting, buffered write)",
    ("io/rows_parquet.py", "row"): "log rows (printf formatting, buffered write)",
    ("io/rows_parquet.py", "block"): "log rows (printf formatting, buffered write)",
    ("io/events.py", "event"): "log events (JSON)",
    ("io/triallog.py", "close"): "log close (fsync, SHA-256 completion marker)",
    ("io/triallog.py", "read_rows"): "read-back of the rows (session scoring)",
    ("run/simulated.py", "logged_rows"): "read-back of the rows (session scoring)",
    ("session/subject.py", "trial_evidence"): "simulated subject's judgement",
    ("session/subject.py", "respond"): "simulated subject's judgement",
    ("session/subject.py", "learn"): "simulated subject's judgement",
    ("analysis/phaseplane.py", "trial_phase_plane"): "Table 1 characteristics (phase plane)",
}
ANALYSIS_PARTS: dict[tuple[str, str], str] = {
    ("io/triallog.py", "read_rows"): "trial logs read for Fig. 12",
    ("analysis/phaseplane.py", "trial_phase_plane"): "phase planes for Fig. 12",
    ("matplotlib/figure.py", "savefig"): "PNG rendering (matplotlib savefig)",
    ("analysis/sessions.py", "read_sessions"): "summary.csv files read",
    ("analysis/table1.py", "table1"): "Table 1 statistics",
}


def _timed(f: Callable[[], Any]) -> tuple[Any, float, float]:
    """(f(), wall s, CPU s of this process: pyarrow encodes a Parquet log in threads of its own, which this
    thread's CPU time would leave out; nothing else runs in the process meanwhile)."""
    w0, c0 = time.perf_counter(), time.process_time()
    r = f()
    return r, time.perf_counter() - w0, time.process_time() - c0


def _on_one_cpu(f: Callable[[], Any]) -> Any:
    """f() with this thread, and the threads it starts, held to one CPU (Linux; elsewhere as it is)."""
    if not hasattr(os, "sched_setaffinity"):
        return f()
    before = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(before)})
    try:
        return f()
    finally:
        os.sched_setaffinity(0, before)


def single_trials(cfg: SimConfig, folder: Path, rows_name: str = CSV_ROWS) -> dict[str, float]:
    """One trial alone per situation, as bbw-sim trial runs it (its rows in ``rows_name``); then the same
    trials without a log and with a session's read-back (from the disk for a CSV, from memory for Parquet,
    as a session does): CPU microseconds per trial-step of each."""
    from ..analysis.phaseplane import trial_phase_plane
    from ..session.subject import trial_evidence
    from ..timebase.simulated import run_logged_trial, run_trial

    steps = wall = cpu = core_cpu = back_cpu = py_cpu = 0.0
    # compiled (or loaded from numba's cache) and the log's libraries imported first: a trial alone in a
    # process of its own pays those once (about a second), which is not what a trial-step costs
    run_logged_trial(
        cfg, TrialSpec(BENCH_MODEL, SITUATIONS[0], BENCH_SEED, BENCH_DRIVER), folder / "warm-up", rows_name=rows_name
    )
    for k, situation in enumerate(SITUATIONS):
        spec = TrialSpec(BENCH_MODEL, situation, BENCH_SEED + k, BENCH_DRIVER)
        run_trial(cfg, spec)  # untimed: the first trials of a process also pay for fresh memory (page faults)
        r, _w, c = _timed(lambda: run_trial(cfg, spec))
        core_cpu += c
        _r, _w, c = _timed(lambda: run_trial(cfg, spec, compiled=False))
        py_cpu += c
        out = folder / f"trial-{k}"
        logged, w, c = _timed(lambda: run_logged_trial(cfg, spec, out, rows_name=rows_name))
        steps += logged.result.rows
        wall += w
        cpu += c

        def back() -> None:
            rows = logged.logged_rows()
            trial_evidence(rows, cfg.driver.road_judgement)
            trial_phase_plane(rows)

        _, _w, c = _timed(back)
        back_cpu += c
    return {
        "steps": steps,
        "wall_s": wall,
        "steps_per_s": steps / wall,
        "cpu_us_per_step": cpu / steps * US_PER_S,
        "core_us_per_step": core_cpu / steps * US_PER_S,
        "python_us_per_step": py_cpu / steps * US_PER_S,
        "log_us_per_step": (cpu - core_cpu) / steps * US_PER_S,
        "readback_us_per_step": back_cpu / steps * US_PER_S,
    }


def _shares(stats: pstats.Stats, parts: dict[tuple[str, str], str], total: float, rest: str) -> list[tuple[str, float]]:
    best: dict[tuple[str, str], float] = {}
    for (filename, _line, func), (_cc, _nc, _tt, ct, _callers) in stats.stats.items():  # type: ignore[attr-defined]
        for (suffix, name), _part in parts.items():
            if func == name and filename.replace(os.sep, "/").endswith(suffix):
                best[(suffix, name)] = max(best.get((suffix, name), 0.0), ct)
    by_part: dict[str, float] = {}
    for key, part in parts.items():
        by_part[part] = by_part.get(part, 0.0) + best.get(key, 0.0)
    rows = sorted(by_part.items(), key=lambda kv: -kv[1])
    return rows + [(rest, max(0.0, total - sum(by_part.values())))]


def profile_session(cfg: SimConfig, protocol: str, folder: Path) -> tuple[list[tuple[str, float]], float, int]:
    """One simulated driver's whole session under cProfile: (part, s) rows, total s, trial-steps."""
    from ..session.runner import run_session
    from ..study.chunks import quiet_output
    from ..study.files import DEFAULT_ROWS_NAME, logged_rows

    prof = cProfile.Profile()
    t0 = time.perf_counter()
    with quiet_output():
        prof.enable()
        run_session(
            cfg,
            subject="01",
            protocol=protocol,
            out=folder,
            seed=BENCH_SEED,
            resume=False,
            driver=BENCH_DRIVER,
            quiet=True,
            rows_name=DEFAULT_ROWS_NAME,
        )
        prof.disable()
    total = time.perf_counter() - t0
    _, steps = logged_rows(folder / "sub-01" / "ses-01")
    return (
        _shares(pstats.Stats(prof), PARTS, total, "the rest (session bookkeeping, the driver loop, ...)"),
        total,
        steps,
    )


def profile_analysis(sessions: Path, folder: Path) -> tuple[list[tuple[str, float]], float]:
    from ..analysis.sessions import analyze

    prof = cProfile.Profile()
    t0 = time.perf_counter()
    prof.enable()
    analyze([sessions], folder)
    prof.disable()
    total = time.perf_counter() - t0
    return _shares(pstats.Stats(prof), ANALYSIS_PARTS, total, "the rest (figures drawn, report, ...)"), total


def _pct(rows: list[tuple[str, float]], total: float) -> list[tuple[str, str, str, str]]:
    return [(name, f"{s:.2f} s", f"{s / total:.0%}" if total > 0 else "-", "") for name, s in rows]


def run(drivers: int, one_core_drivers: int, protocol: str, keep: Path | None) -> int:
    from ..study.runner import study

    cfg = load_config()
    cpus = usable_cpus()
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    console.info(
        f"bench-study: {cpus} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} at the start "
        f"(a busy machine is slower: these are this machine's figures now, not a timed test)"
    )
    root = Path(tempfile.mkdtemp(prefix="bbw-bench-study-")) if keep is None else keep
    root.mkdir(parents=True, exist_ok=True)
    try:
        for writer in ROW_WRITERS.values():
            fmt = writer.format
            one = single_trials(cfg, root / f"single-{fmt}", f"trial{writer.suffix}")
            per = one["cpu_us_per_step"] + one["readback_us_per_step"]  # what a session spends per trial-step
            console.figures_table(
                f"one trial alone, rows as trial.{fmt} (bbw-sim trial in simulated time, the four "
                f"situations, model 4); the share: of a session's CPU per trial-step",
                [
                    ("trial-steps per second (wall)", f"{one['steps_per_s']:,.0f}", "", ""),
                    ("CPU per trial-step, the trial with its log", f"{one['cpu_us_per_step']:.2f} µs", "", ""),
                    (
                        "  the core alone (run_trial, no log; compiled)",
                        f"{one['core_us_per_step']:.2f} µs",
                        f"{one['core_us_per_step'] / per:.0%}",
                        "",
                    ),
                    (
                        "  (the same core stepped tick by tick in Python, as the real-time loop does)",
                        f"{one['python_us_per_step']:.1f} µs",
                        "",
                        "",
                    ),
                    (
                        f"  the log (trial.{fmt}: formatting, writing, fsync, marker)",
                        f"{one['log_us_per_step']:.2f} µs",
                        f"{one['log_us_per_step'] / per:.0%}",
                        "",
                    ),
                    (
                        "a session's read-back after the trial (the rows, judge, phase plane)",
                        f"{one['readback_us_per_step']:.2f} µs",
                        f"{one['readback_us_per_step'] / per:.0%}",
                        "",
                    ),
                ],
            )
        parts, total, steps = profile_session(cfg, protocol, root / "profile")
        console.figures_table(
            f"one driver's {protocol} session under cProfile: {steps:,} trial-steps in {total:.1f} s "
            f"(the profiler slows small calls most: read the shares, not the seconds)",
            _pct(parts, total),
        )
        r1 = _on_one_cpu(
            lambda: study(
                cfg,
                drivers=one_core_drivers,
                seed=BENCH_SEED,
                out=root / "one-core",
                protocol=protocol,
                workers=1,
                quiet=True,
            )
        )
        aparts, atotal = profile_analysis(root / "one-core" / "sessions", root / "analysis-profile")
        console.figures_table(
            f"the analysis of the {one_core_drivers}-driver study under cProfile ({atotal:.1f} s)", _pct(aparts, atotal)
        )
        rn = study(
            cfg, drivers=drivers, seed=BENCH_SEED, out=root / "all-cores", protocol=protocol, workers=cpus, quiet=True
        )
    finally:
        if keep is None:
            shutil.rmtree(root, ignore_errors=True)
    one_rate = r1.steps / r1.drivers_wall_s
    all_rate = rn.steps / rn.drivers_wall_s
    wall = rn.drivers_wall_s + rn.analysis_wall_s
    scaled = wall * TARGET_DRIVERS / drivers
    verdict = "met" if scaled <= TARGET_WALL_S else f"missed: {scaled / TARGET_WALL_S:.1f}x the target"
    console.figures_table(
        "the study",
        [
            ("one trial alone: trial-steps/s", f"{one['steps_per_s']:,.0f}", "", ""),
            (
                f"study on one core ({one_core_drivers} drivers, in-process, held to one CPU): trial-steps/s",
                f"{one_rate:,.0f}",
                "",
                "",
            ),
            (
                f"study on {cpus} cores ({drivers} drivers, {cpus} worker processes): trial-steps/s",
                f"{all_rate:,.0f}",
                "",
                "",
            ),
            ("  speed-up over one core", f"{all_rate / one_rate:.2f}x", f"{cpus}x", ""),
            (f"{drivers}-driver study: drivers (sessions with their logs)", f"{rn.drivers_wall_s:.1f} s", "", ""),
            (
                f"{drivers}-driver study: analysis (Table 1, Figs. 12-14, report, comparison)",
                f"{rn.analysis_wall_s:.1f} s",
                "",
                "",
            ),
            (
                f"{drivers}-driver study: wall time"
                + ("" if drivers == TARGET_DRIVERS else f" (scaled to {TARGET_DRIVERS} drivers: {scaled:.1f} s)"),
                f"{wall:.1f} s",
                f"<= {TARGET_WALL_S:g} s",
                verdict,
            ),
            (f"{drivers}-driver study: trial-steps, CPU", f"{rn.steps:,}, {rn.cpu_s:.1f} s", "", ""),
        ],
    )
    console.info(
        f"bench-study: one trial {one['steps_per_s']:,.0f} trial-steps/s; study on one core {one_rate:,.0f}, "
        f"on {cpus} cores {all_rate:,.0f} trial-steps/s; {drivers} drivers in {wall:.1f} s wall "
        f"({rn.drivers_wall_s:.1f} s sessions + {rn.analysis_wall_s:.1f} s analysis; target "
        f"{TARGET_WALL_S:g} s for {TARGET_DRIVERS}: {verdict}); CPU per trial-step: core "
        f"{one['core_us_per_step']:.1f} µs, log {one['log_us_per_step']:.1f} µs, read-back "
        f"{one['readback_us_per_step']:.1f} µs"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bbw_sim.bench.study", description=__doc__.splitlines()[0])
    p.add_argument("--drivers", type=int, default=TARGET_DRIVERS, help="drivers of the all-cores study (default 16)")
    p.add_argument("--one-core-drivers", type=int, default=2, help="drivers of the one-core study (default 2)")
    p.add_argument("--protocol", default="park2005", help="protocol file, or park2005 (default)")
    p.add_argument("--keep", type=Path, default=None, metavar="DIR", help="keep the bench's folders here")
    a = p.parse_args(argv)
    try:
        return run(a.drivers, a.one_core_drivers, a.protocol, a.keep)
    except UserError as exc:
        console.error_line(str(exc))
        return EXIT_USER_ERROR


if __name__ == "__main__":
    raise SystemExit(main())
