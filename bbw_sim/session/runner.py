"""``bbw-sim session``: one subject through the whole protocol, unattended, crash-safe and resumable.

The protocol file (:mod:`bbw_sim.session.protocol`) becomes a seeded plan of
trials: practice, then the paper's three experiments in a random order.  Each
trial runs in its own folder in the trial log contract; once its logs are
closed and synced, the subject's road-condition response (the simulated
subject's judgement, :mod:`bbw_sim.session.subject`, from what it felt in that
trial) and the scores of sec. 4.3 (:mod:`bbw_sim.session.scoring`) go into one
fsynced row of summary.csv.  In real time (and with CSV logs) only then does
the next trial begin; a simulated trial's Parquet log is closed, its marker
written and its summary row appended by a thread while the next trial runs, in
the same order (:mod:`bbw_sim.io.background`).  The folder layout is
:mod:`bbw_sim.io.session`'s.

``--resume`` takes the subject's newest session, re-plans it from the seed in
its session.json (the same order), keeps every trial summary.csv names, moves
the folder of the trial that was cut short aside (``.interrupted-<k>``), runs it
again from its start and goes on.  The simulated subject relearns its practice
from the practice trials' logs, and each judgement draws its perception noise
from (session seed, trial index), so a resumed session ends with the summary of
an uninterrupted one.

A session runs in simulated time (``--rig sim``) or in real time on a rig
(``--rig CONFIG``), where the display puts the road question, the practice
prompt and the breaks to a person.
"""

from __future__ import annotations

import math
import signal
import threading
import time
import zlib
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import __version__, console
from ..io.files import now_iso, sha256_file
from ..errors import UserError
from ..io.background import InOrder
from ..io.session import (STATUS_ABORTED, STATUS_COMPLETE, STATUS_RUNNING, SessionFolder, trial_folder_name,
                          update_participants)
from ..io.triallog import read_rows, rows_file
from ..phases import Phase
from .protocol import MAX_PRACTICE_TRIALS, PlannedTrial, breaks_after, load_protocol, plan, \
    resolve_protocol
from .scoring import Response, adaptation_score, road_score
from .subject import RoadJudge, trial_evidence
from ..trial import COLUMNS, UNITS, SimConfig, TrialSpec
from ..analysis.phaseplane import PhasePlane, trial_phase_plane
from ..models.population import MAX_DRIVER_INDEX
from ..timebase.simulated import run_logged_trial

#: Mixed into the generators of the simulated subject's perception noise: (session seed, this key,
#: trial index, RESPOND_KEY or LEARN_KEY), one per judgement, so a resumed session draws what an
#: unbroken one drew.
JUDGE_SEED_KEY = 0x5B1EC7
RESPOND_KEY, LEARN_KEY = 0, 1
#: summary.csv, in order: name -> (unit, meaning).  "" is a missing value (pandas NaN, R NA).
SUMMARY = {
    "trial": ("-", "trial index in the session's plan, from 0"),
    "block": ("-", "practice, or the experiment's name"),
    "experiment": ("-", "0 for practice, 1.. the experiments in protocol order"),
    "model": ("-", "brake system, 1-5 (paper sec. 4.2)"),
    "situation": ("-", "gentle-dry, gentle-wet, emergency-dry or emergency-wet"),
    "road": ("-", "dry or wet"),
    "lead_event": ("-", "gentle or emergency: how the lead car brakes"),
    "seed": ("-", "the trial's seed (bbw-sim trial --seed)"),
    "driver": ("-", "the simulated driver (bbw-sim trial --driver)"),
    "outcome": ("-", "stopped, collision or timeout; aborted when a rig fault stopped the trial (no scores)"),
    "collided": ("0/1", "the car hit the lead car"),
    "collision_speed_m_s": ("m/s", "own speed at the collision (empty without one)"),
    "stop_gap_m": ("m", "distance to the lead car when stopped (empty without a stop)"),
    "initial_headway_m": ("m", "the gap at the start (headway time x speed)"),
    "adaptation_score": ("points", "situation adaptation, sec. 4.3 (bbw_sim.session.scoring)"),
    "response": ("1-5", "road-condition answer: 1 definitely dry ... 5 definitely wet/icy (empty if not asked)"),
    "response_latency_s": ("s", "from the question on screen to the key (a real subject; empty otherwise)"),
    "road_score": ("points", "road-condition score, sec. 4.3, -2..+2 (empty if not asked)"),
    "peak_stroke_m": ("m", "Table 1: peak pedal depression, brake onset to stop"),
    "peak_stroke_rate_m_s": ("m/s", "Table 1: peak pedal depression speed"),
    "phase_plane_area_m2_s": ("m^2/s", "Table 1: phase-plane area above the stroke axis"),
    "folder": ("-", "the trial's folder in this session"),
}
SUMMARY_COLUMNS = tuple(SUMMARY)
SESSION_PNG = "session.png"  # --plot draws the session's summary here
#: A display RATING event's code (-2 definitely dry .. +2 definitely wet/icy) plus this is the
#: 1-5 response of summary.csv (bbw_sim.display.channels.RESPONSES, bbw_sim.session.scoring.Response).
RESPONSE_CODE_OFFSET = 3
PROMPT_POLL_S = 0.02  # s, how often the screens between trials look for a key
MESSAGE_PRACTICE_CONTINUE = 4  # display.yaml messages: "Practice. Press Enter when you feel confident ..."


def driver_for_subject(subject: str) -> int:
    """The simulated driver of a subject label: its number if it is one (sub-07 -> driver 7), else a
    stable hash of the label (never 0, the mean driver)."""
    if subject.isdigit():
        return min(int(subject), MAX_DRIVER_INDEX)
    return zlib.crc32(subject.encode()) % MAX_DRIVER_INDEX + 1


def _columns_doc() -> dict[str, Any]:
    return {"summary.csv": {k: {"unit": u, "description": d} for k, (u, d) in SUMMARY.items()},
            "trial.csv": {c: {"unit": UNITS.get(c, "-")} for c in COLUMNS}}


def _unscored_row(cfg: SimConfig, p: PlannedTrial, driver: int, folder: Path, summary: dict[str, Any]) -> dict:
    """A trial a fault aborted: what it was and that it was aborted; no scores (not the subject's doing)."""
    sit = cfg.scenario.situations[p.situation]
    return {"trial": p.index, "block": p.block, "experiment": p.experiment, "model": p.model,
            "situation": p.situation, "road": "dry" if sit.road == "dry" else "wet", "lead_event": sit.lead,
            "seed": p.seed, "driver": driver, "outcome": summary.get("outcome") or "aborted",
            "initial_headway_m": cfg.scenario.headway_s * cfg.scenario.initial_speed_m_s, "folder": folder.name}


def _closing(logged: Any, s: SessionFolder, row: dict[str, Any]) -> Callable[[], None]:
    """The job that makes a trial whole on disk, in order: its logs closed and its completion marker
    written (LoggedTrial.close), then its row appended to summary.csv."""

    def job() -> None:
        logged.close()
        s.append_summary(SUMMARY_COLUMNS, row)

    return job


def _trial_row(cfg: SimConfig, p: PlannedTrial, driver: int, folder: Path, summary: dict[str, Any],
               response: int | None, pp: PhasePlane) -> dict[str, Any]:
    """The trial's summary.csv row; ``pp`` is the phase plane of its rows as logged."""
    sit = cfg.scenario.situations[p.situation]
    wet = sit.road != "dry"
    headway = cfg.scenario.headway_s * cfg.scenario.initial_speed_m_s
    collided = summary["outcome"] == "collision"
    stopped = summary["outcome"] == "stopped"

    def finite(v: Any) -> float | None:
        return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)

    return {
        "trial": p.index, "block": p.block, "experiment": p.experiment, "model": p.model,
        "situation": p.situation, "road": "wet" if wet else "dry", "lead_event": sit.lead, "seed": p.seed,
        "driver": driver, "outcome": summary["outcome"], "collided": int(collided),
        "collision_speed_m_s": finite(summary.get("collision_speed_m_s")),
        "stop_gap_m": finite(summary.get("stop_gap_m")), "initial_headway_m": headway,
        "adaptation_score": adaptation_score(sit.lead, finite(summary.get("stop_gap_m")), headway, collided,
                                             finite(summary.get("collision_speed_m_s")), stopped),
        "response": response, "road_score": road_score(response, wet) if response is not None else None,
        "peak_stroke_m": pp.peak_depression_m, "peak_stroke_rate_m_s": pp.peak_speed_m_s,
        "phase_plane_area_m2_s": pp.area_m2_s, "folder": folder.name,
    }


class PersonAtDisplay:
    """A real subject between trials: the display's road question, the practice prompt, the break
    and end screens; the answers are the display's key events (keys 1-5, Enter).  Esc/E (E-stop) or a
    closed window stops the session (resumable), as Ctrl-C does."""

    def __init__(self, screen: Any, stop: dict[str, Any]) -> None:
        from ..display.channels import EventKind

        self.screen, self.stop, self.kinds, self.phase = screen, stop, EventKind, Phase

    def _events(self) -> list[Any]:
        evs = self.screen.events.poll()
        for e in evs:
            if e.kind in (self.kinds.ESTOP, self.kinds.QUIT):
                self.stop["signal"] = self.stop["signal"] or signal.SIGTERM
        return evs

    def rate(self, trial: int) -> tuple[int, float] | None:
        """Show the road question for ``trial`` (1-based) until the subject answers; (1-5, latency)."""
        self._events()  # keys pressed before the question are not answers
        self.screen.show(self.phase.RATING, trial=trial)
        t0 = time.monotonic()
        while self.stop["signal"] is None:
            for e in self._events():
                if e.kind == self.kinds.RATING and e.trial == trial:
                    self.screen.show(self.phase.IDLE)
                    return e.response + RESPONSE_CODE_OFFSET, time.monotonic() - t0
            time.sleep(PROMPT_POLL_S)
        return None

    def wants_to_go_on(self, seconds: float) -> bool:
        """After a practice trial: True if the subject pressed Enter within ``seconds``."""
        self._events()
        self.screen.show(self.phase.IDLE, message=MESSAGE_PRACTICE_CONTINUE)
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.stop["signal"] is None:
            if any(e.kind == self.kinds.CONTINUE for e in self._events()):
                self.screen.show(self.phase.IDLE)
                return True
            time.sleep(PROMPT_POLL_S)
        self.screen.show(self.phase.IDLE)
        return False

    def rest(self, seconds: float, bar: Any) -> None:
        """The break screen with its countdown, on the display and the experimenter's terminal."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0.0 and self.stop["signal"] is None:
            self.screen.show(self.phase.BREAK, t_s=left)
            bar.running(f"break · {left:.0f} s left")
            self._events()
            time.sleep(PROMPT_POLL_S)
        self.screen.show(self.phase.IDLE)

    def end(self, seconds: float) -> None:
        self.screen.show(self.phase.END)
        time.sleep(seconds)


def _live_trial(cfg: SimConfig, spec: TrialSpec, folder: Path, screen: Any, with_plant: bool,
                monitor: Any = None, trial_base: int = 0) -> tuple[dict | None, float, str | None]:
    """One trial in real time (its own bus session and, with the plant, its own plant process with
    this trial's seed): (the trial's summary, its trial time, None), (None, t, None) when
    interrupted, or (summary, t, the one-line reason) when a fault aborted it (motor off).
    ``monitor``: the live monitor's shared view, numbered from ``trial_base`` + 1."""
    from ..timebase.live.loop import LiveLoop

    rep = LiveLoop(cfg, with_plant=with_plant, display=screen, monitor=monitor,
                     trial_base=trial_base).run([spec], lambda i, s: folder)
    rec = rep.trials[-1]
    duration = rep.stats.ticks_scheduled * cfg.dt
    if rep.interrupted:
        return None, duration, None
    if rep.aborted:
        why = rep.aborted.replace("_", " ") + (f": {rep.abort_detail}" if rep.abort_detail else "")
        return rec.summary, duration, f"trial {folder.name} aborted at t={rep.abort_t_s:.3f} s: {why} (torque zeroed)"
    return rec.summary, duration, None


def run_session(cfg: SimConfig, *, subject: str, protocol: str, out: Path, seed: int, resume: bool,
                rig: str = "sim", with_plant: bool = False, display: str = "auto", driver: int | None = None,
                quiet: bool = False, plot: bool = False, monitor: bool = True,
                monitor_udp: tuple[str, int] | None = None, row_format: str = "csv",
                on_trial: Callable[[dict[str, Any], PhasePlane], None] | None = None) -> int:
    """Run (or resume) one subject's session; exit status 0, or 130 when stopped by a signal (any of
    :data:`bbw_sim.timebase.live.loop.STOP_SIGNALS`: SIGINT, SIGTERM, SIGHUP, SIGQUIT, between trials or
    in one: session.json then says ``aborted`` with ``ended`` set, and ``--resume`` goes on).
    In real time the experimenter's live monitor runs for the whole session (its panel with
    ``monitor`` on a terminal, its UDP JSON stream to ``monitor_udp``), and the real-time
    measures the system refuses are printed before the first trial.
    ``cfg.rig`` set: real time on that rig, a person on it who answers on the display
    (:class:`PersonAtDisplay`), or with ``with_plant`` the virtual plant and its simulated subject.
    ``row_format`` (simulated time only): the trials' rows as trial.csv or trial.parquet
    (:data:`bbw_sim.io.triallog.ROW_FORMATS`; a real-time trial always logs its rows as CSV).
    ``on_trial(row, phase_plane)``: called with each scored trial's summary row and phase plane."""
    realtime = cfg.rig is not None
    proto_path = resolve_protocol(protocol)
    proto = load_protocol(proto_path, cfg)
    proto_sha = sha256_file(proto_path)
    if resume:
        s = SessionFolder.latest(out, subject)
        s.lock()
        info = s.read_session()
        if info.get("status") == STATUS_COMPLETE:
            s.unlock()
            raise UserError(f"--resume: {s.path} is complete; nothing to resume (a new session: drop --resume)")
        if info.get("protocol_sha256") != proto_sha:
            s.unlock()
            raise UserError(f"--resume: {s.path} ran protocol {info.get('protocol')} with SHA-256 "
                            f"{str(info.get('protocol_sha256'))[:12]}..., not this one ({proto_sha[:12]}...)")
        seed = int(info["seed"])
        driver = int(info["simulated_driver"])
        info["status"] = STATUS_RUNNING
        info.setdefault("resumed", []).append(now_iso())
        s.write_session(info)
        s.write_columns(_columns_doc())  # a session killed right after session.json lacks these two
        s.start_summary(SUMMARY_COLUMNS)
        s.event("resume", at=now_iso())
    else:
        s = SessionFolder.new(out, subject)
        s.lock()
        driver = driver_for_subject(subject) if driver is None else driver
        info = {"subject": subject, "session": s.label, "protocol": str(proto_path), "protocol_name": proto.name,
                "protocol_sha256": proto_sha, "seed": seed, "rig": rig,
                "mode": "real-time" if realtime else "simulated-time", "with_plant": with_plant,
                "simulated_driver": driver, "bbw_sim_version": __version__, "config_sha256": cfg.digest,
                "config": {k: str(v) for k, v in sorted(cfg.files.items())},
                "config_resolved": cfg.resolved,
                "started": now_iso(), "ended": None, "status": STATUS_RUNNING}
        s.write_session(info)
        s.write_columns(_columns_doc())
        s.start_summary(SUMMARY_COLUMNS)
        s.event("start", at=info["started"], seed=seed, driver=driver)
        update_participants(out, subject, {"simulated_driver": driver})
    assert driver is not None
    real = realtime and not with_plant  # a person on the rig: the display asks, the person answers
    rows_done = s.read_summary()
    done = {int(r["trial"]) for r in rows_done}
    practised = sum(1 for r in rows_done if r["block"] == "practice")

    fixed = plan(proto, seed) if not real else []  # a simulated subject's plan never changes: drawn once

    def current_plan() -> list[PlannedTrial]:
        """The plan; a real subject's practice stays open (one more trial each time) until it
        presses Enter, and the number it ran is then kept in session.json for --resume."""
        if not real:
            return fixed
        n = info.get("practice_trials")
        if n is None:
            n = min(practised + 1, MAX_PRACTICE_TRIALS) if proto.practice.models else 0
        return plan(proto, seed, practice_trials=n)

    judge = RoadJudge(cfg.driver.road_judgement, np.random.default_rng([seed, JUDGE_SEED_KEY]))  # rng per use
    judgement = cfg.driver.road_judgement

    def learn(p: PlannedTrial, ev: Any) -> None:
        judge.rng = np.random.default_rng([seed, JUDGE_SEED_KEY, p.index, LEARN_KEY])  # as in an unbroken run
        judge.learn(ev)

    for p in current_plan():  # what the simulated subject learned in the practice it has done
        if p.practice and p.index in done and not real:
            learn(p, trial_evidence(read_rows(rows_file(s.path / trial_folder_name(p.index, p.model, p.situation))),
                                    judgement))
    stop: dict[str, Any] = {"signal": None}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signal"] = signum

    screen = mon = None
    warnings: tuple[str, ...] = ()
    if realtime:
        from ..timebase.live.loop import realtime_warnings

        warnings = realtime_warnings(cfg)
        console.realtime_warnings(warnings)  # before the first trial, not only in its log
        from ..io.rtlog import start_resource_tracker

        start_resource_tracker()  # before the display's and the monitor's shared memory: a hang-up cannot kill it
    if realtime and display != "off":
        from ..display.loopside import LoopDisplay

        screen = LoopDisplay.start(cfg, None, None if display == "auto" else display)
    if real and screen is None:
        raise UserError("a session with a real subject needs the display (--display off is for the plant)")
    person = PersonAtDisplay(screen, stop) if real else None
    if realtime:
        from ..timebase.live.single import start_monitor

        mon = start_monitor(monitor, monitor_udp, warnings, quiet)
    from ..timebase.stopping import EXIT_INTERRUPTED, STOP_SIGNALS  # Ctrl-C, kill, a closed terminal (SIGHUP), Ctrl-\

    # only a process's main thread may set handlers: a session in a worker thread (a Dask worker's) is
    # stopped by its worker, as any task is
    on_main = threading.current_thread() is threading.main_thread()
    old = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS} if on_main else {}
    status = STATUS_ABORTED
    sim_s = 0.0  # s of simulated trial time run by this process
    # a simulated trial's Parquet log is closed, and its summary row appended, in a thread while the next
    # trial runs (bbw_sim.io.background); a CSV log is read back from the disk, so it is closed first
    closer = InOrder("bbw-sim-trial-close") if not realtime and row_format == "parquet" else None
    unclosed: list[Any] = []  # a trial run whose logs are neither closed nor handed to the closer
    wall0 = time.monotonic()
    trials = current_plan()
    try:
        with console.SessionProgress(len(trials), len(done), quiet,
                                     forward=mon.send if mon is not None and mon.panel else None) as bar:
            while stop["signal"] is None:
                trials = current_plan()
                pauses = breaks_after(trials)
                bar.total(len(trials))
                p = next((t for t in trials if t.index not in done), None)
                if p is None:
                    break
                folder = s.path / trial_folder_name(p.index, p.model, p.situation)
                aside = s.set_aside(folder)
                if aside is not None:
                    s.event("set_aside", trial=p.index, folder=aside.name)
                bar.running(f"{p.block} · trial {p.index + 1}/{len(trials)} · model {p.model} · {p.situation}")
                s.event("trial", trial=p.index, block=p.block, model=p.model, situation=p.situation, seed=p.seed)
                spec = TrialSpec(p.model, p.situation, p.seed, driver)
                logged = None
                if realtime:
                    watch = {} if mon is None else {"monitor": mon.shared, "trial_base": p.index}
                    summary, duration_s, fault = _live_trial(cfg, spec, folder, screen, with_plant, **watch)
                    if summary is None:  # interrupted: the trial is cut, the session resumable
                        stop["signal"] = stop["signal"] or signal.SIGINT
                        break
                    if fault is not None:
                        s.event("trial_aborted", trial=p.index, reason=fault)
                        if proto.on_rig_fault == "stop":
                            from ..errors import RigError

                            raise RigError(f"{fault}; the completed trials are kept in {s.path}: check the rig, "
                                           f"then --resume (it runs this trial again)")
                        s.append_summary(SUMMARY_COLUMNS, _unscored_row(cfg, p, driver, folder, summary))
                        done.add(p.index)
                        bar.finished(f"  {p.block} {p.index + 1}/{len(trials)}: {fault}; the session goes on "
                                     f"(protocol on_rig_fault: continue)")
                        continue
                else:
                    logged = run_logged_trial(cfg, spec, folder, row_format=row_format, defer_close=closer is not None)
                    if logged.close is not None:
                        unclosed.append(logged)
                    summary, duration_s = logged.result.summary, logged.result.duration_s
                sim_s += duration_s
                # what was logged: scored and judged from the disk, or from memory when that is the same (Parquet)
                rows = logged.logged_rows() if logged is not None else read_rows(rows_file(folder))
                response, latency = None, None
                if p.ask_road and person is not None:
                    answered = person.rate(p.index + 1)
                    if answered is None:
                        break  # stopped while the question was on screen: the trial runs again on --resume
                    response, latency = answered
                    s.event("rating", trial=p.index, response=response, latency_s=latency)
                elif p.ask_road or (p.practice and not real):
                    ev = trial_evidence(rows, judgement)
                    if p.ask_road:
                        judge.rng = np.random.default_rng([seed, JUDGE_SEED_KEY, p.index, RESPOND_KEY])
                        response = int(judge.respond(ev))
                    if p.practice:
                        learn(p, ev)
                pp = trial_phase_plane(rows)
                row = _trial_row(cfg, p, driver, folder, summary, response, pp) | {"response_latency_s": latency}
                if on_trial is not None:
                    on_trial(row, pp)
                if closer is not None and logged is not None and logged.close is not None:
                    closer.submit(_closing(logged, s, row))  # once the trial before is closed (raises its error)
                    unclosed.remove(logged)
                else:
                    s.append_summary(SUMMARY_COLUMNS, row)
                done.add(p.index)
                said = "" if response is None else f", answered {Response(response).name.lower()} " \
                                                   f"(road score {row['road_score']:+d})"
                bar.finished(f"  {p.block} {p.index + 1}/{len(trials)} model {p.model} {p.situation}: "
                             f"{row['outcome']}, adaptation {row['adaptation_score']:.2f}{said}")
                if p.practice and person is not None and info.get("practice_trials") is None:
                    practised += 1
                    if practised >= MAX_PRACTICE_TRIALS or person.wants_to_go_on(proto.practice.continue_prompt_s):
                        info["practice_trials"] = practised
                        s.write_session(info)
                        s.event("practice_done", trials=practised)
                if p.index in pauses:
                    s.event("break", after_trial=p.index, seconds=proto.break_s, simulated=person is None)
                    if person is not None:
                        person.rest(proto.break_s, bar)
        if closer is not None:
            closer.wait()  # the last trial's logs and summary row (raises the error of a failed write)
        if stop["signal"] is None and all(t.index in done for t in current_plan()):
            status = STATUS_COMPLETE
            if person is not None:
                person.end(proto.end_screen_s)
    finally:
        for lt in unclosed:  # run, but not logged whole (an error or a signal came first): no marker
            lt.abandon()
        if closer is not None:
            closer.close()  # a failed close was raised above, unless something else was on its way
        for sig, h in old.items():
            signal.signal(sig, h)
        if mon is not None:
            mon.stop()
        if screen is not None:
            screen.stop()
        info["status"] = status
        info["ended"] = now_iso()
        try:
            s.write_session(info)
            s.event("end", at=info["ended"], status=status)
        finally:
            s.unlock()
    if status != STATUS_COMPLETE:
        console.warn(f"session stopped; every completed trial is in {s.path}; go on with --resume")
        return EXIT_INTERRUPTED
    console.info(f"session complete: {len(trials)} trials in {s.path} (summary.csv); this run: "
                 f"{sim_s / 60:.1f} min of trials in {time.monotonic() - wall0:.1f} s wall")
    if plot:
        from ..analysis.plots import plot_session

        console.info(f"  plot: {plot_session(s.path, s.path / SESSION_PNG)}")
    return 0
