"""The three ways a session's trials run, behind one interface the session's loop drives:

* :class:`SimulatedSubject` -- simulated time, the simulated subject in-process (``--rig sim``);
* :class:`PlantSubject`     -- real time over CAN against the virtual plant and its simulated subject
  (``--rig CONFIG --with-plant``);
* :class:`Person`           -- real time over CAN with a person on the rig, who answers on the display.

Each mode runs a trial (:meth:`Mode.run_trial`), gives the road answer (:meth:`Mode.answer`), files the
trial's summary row (:meth:`Mode.record`) and owns what it starts (display, live monitor, the
background closer of Parquet logs) from :meth:`Mode.start` to :meth:`Mode.close`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ... import console
from ...config import SimConfig
from ...errors import UserError
from ...io.background import InOrder
from ...io.session import SessionFolder, trial_folder_name
from ...io.triallog import read_rows, row_writer, rows_file
from ...timebase.simulated import run_logged_trial
from ...trial import TrialSpec
from ..protocol import PlannedTrial, Protocol, plan
from ..subject import RoadJudge, trial_evidence
from .person import PersonAtDisplay
from .summary import SUMMARY_COLUMNS

#: Mixed into the generators of the simulated subject's perception noise: (session seed, this key,
#: trial index, RESPOND_KEY or LEARN_KEY), one per judgement, so a resumed session draws what an
#: unbroken one drew.
JUDGE_SEED_KEY = 0x5B1EC7
RESPOND_KEY, LEARN_KEY = 0, 1
#: What :meth:`Mode.answer` returns when the session was stopped while the question was on screen.
STOPPED = object()


@dataclass
class Ran:
    """One trial as it ran: its summary (None: interrupted, the session stops), its trial time, the
    one-line reason a fault aborted it (or None) and, for a Parquet log closed in the background,
    the still open log."""

    summary: dict[str, Any] | None
    duration_s: float
    fault: str | None = None
    logged: Any = None

    def rows(self, folder: Path) -> Any:
        """What was logged: from memory when that is the same as the disk (Parquet), else from the disk."""
        return self.logged.logged_rows() if self.logged is not None else read_rows(rows_file(folder))


class SimulatedJudge:
    """The simulated subject's road judgement (:class:`~bbw_sim.session.subject.RoadJudge`), with its
    perception noise drawn per trial from (session seed, trial index), so a resumed session judges as
    an unbroken one."""

    def __init__(self, cfg: SimConfig, seed: int) -> None:
        self.seed, self.judgement = seed, cfg.driver.road_judgement
        self.judge = RoadJudge(self.judgement, np.random.default_rng([seed, JUDGE_SEED_KEY]))  # rng per use

    def learn(self, p: PlannedTrial, ev: Any) -> None:
        self.judge.rng = np.random.default_rng([self.seed, JUDGE_SEED_KEY, p.index, LEARN_KEY])
        self.judge.learn(ev)

    def relearn(self, trials: list[PlannedTrial], done: set[int], folder: Path) -> None:
        """What it learned in the practice trials a resumed session has done already."""
        for p in trials:
            if p.practice and p.index in done:
                self.learn(
                    p,
                    trial_evidence(
                        read_rows(rows_file(folder / trial_folder_name(p.index, p.model, p.situation))), self.judgement
                    ),
                )

    def answer(self, p: PlannedTrial, rows: Any) -> tuple[int | None, float | None]:
        """The road answer (1-5) when the plan asks for one, after learning from a practice trial."""
        response = None
        if p.ask_road or p.practice:
            ev = trial_evidence(rows, self.judgement)
            if p.ask_road:
                self.judge.rng = np.random.default_rng([self.seed, JUDGE_SEED_KEY, p.index, RESPOND_KEY])
                response = int(self.judge.respond(ev))
            if p.practice:
                self.learn(p, ev)
        return response, None


class Mode:
    """What the session's loop asks of a mode (see the module docstring)."""

    realtime = False
    person: PersonAtDisplay | None = None
    #: the live monitor's process (real time), whose panel also draws the session's progress
    monitor: Any = None

    _fixed: list[PlannedTrial] | None = None

    def plan(self, proto: Protocol, seed: int, info: dict[str, Any], practised: int) -> list[PlannedTrial]:
        """The session's plan; a simulated subject's never changes: drawn once."""
        if self._fixed is None:
            self._fixed = plan(proto, seed)
        return self._fixed

    def start(self, stop: dict[str, Any]) -> None:
        """Before the first trial (``stop["signal"]`` is set by the session's signal handlers)."""

    def run_trial(self, cfg: SimConfig, p: PlannedTrial, spec: TrialSpec, folder: Path) -> Ran:
        raise NotImplementedError

    def answer(self, p: PlannedTrial, rows: Any) -> Any:
        """(response 1-5 or None, latency in s or None), or :data:`STOPPED`."""
        raise NotImplementedError

    def record(self, s: SessionFolder, row: dict[str, Any], ran: Ran) -> None:
        """The trial's summary row, appended to summary.csv (fsynced) before the next trial is filed."""
        s.append_summary(SUMMARY_COLUMNS, row)

    def finish(self) -> None:
        """After the last trial ran: what is still being written is written (raises its error)."""

    def close(self) -> None:
        """On every way out: what the mode started is stopped."""


class SimulatedSubject(Mode):
    """Simulated time: the simulated subject in-process, as fast as the core goes.  A log written whole at
    close (``whole_at_close`` of the rows file's writer: Parquet) is closed, its marker written and its
    summary row appended by a thread while the next trial runs, in the same order
    (:class:`~bbw_sim.io.background.InOrder`); a CSV log is read back from the disk, so it is closed first."""

    def __init__(self, cfg: SimConfig, seed: int, rows_name: str) -> None:
        self.judge = SimulatedJudge(cfg, seed)
        self.rows_name = rows_name
        self.closer = InOrder("bbw-sim-trial-close") if row_writer(rows_name).whole_at_close else None
        self.unclosed: list[Any] = []  # a trial run whose logs are neither closed nor handed to the closer

    def run_trial(self, cfg: SimConfig, p: PlannedTrial, spec: TrialSpec, folder: Path) -> Ran:
        logged = run_logged_trial(cfg, spec, folder, rows_name=self.rows_name, defer_close=self.closer is not None)
        if logged.close is not None:
            self.unclosed.append(logged)
        return Ran(logged.result.summary, logged.result.duration_s, logged=logged)

    def answer(self, p: PlannedTrial, rows: Any) -> Any:
        return self.judge.answer(p, rows)

    def record(self, s: SessionFolder, row: dict[str, Any], ran: Ran) -> None:
        logged = ran.logged
        if self.closer is not None and logged is not None and logged.close is not None:
            self.closer.submit(_closing(logged, s, row))  # once the trial before is closed (raises its error)
            self.unclosed.remove(logged)
        else:
            s.append_summary(SUMMARY_COLUMNS, row)

    def finish(self) -> None:
        if self.closer is not None:
            self.closer.wait()  # the last trial's logs and summary row (raises the error of a failed write)

    def close(self) -> None:
        for lt in self.unclosed:  # run, but not logged whole (an error or a signal came first): no marker
            lt.abandon()
        if self.closer is not None:
            self.closer.close()  # a failed close was raised above, unless something else was on its way


def _closing(logged: Any, s: SessionFolder, row: dict[str, Any]) -> Callable[[], None]:
    """The job that makes a trial whole on disk, in order: its logs closed and its completion marker
    written (LoggedTrial.close), then its row appended to summary.csv."""

    def job() -> None:
        logged.close()
        s.append_summary(SUMMARY_COLUMNS, row)

    return job


def live_trial(
    cfg: SimConfig,
    spec: TrialSpec,
    folder: Path,
    screen: Any,
    with_plant: bool,
    monitor: Any = None,
    trial_base: int = 0,
) -> tuple[dict | None, float, str | None]:
    """One trial in real time (its own bus session and, with the plant, its own plant process with
    this trial's seed): (the trial's summary, its trial time, None), (None, t, None) when
    interrupted, or (summary, t, the one-line reason) when a fault aborted it (motor off).
    ``monitor``: the live monitor's shared view, numbered from ``trial_base`` + 1."""
    from ...timebase.live.loop import LiveLoop

    rep = LiveLoop(cfg, with_plant=with_plant, display=screen, monitor=monitor, trial_base=trial_base).run(
        [spec], lambda i, s: folder
    )
    rec = rep.trials[-1]
    duration = rep.stats.ticks_scheduled * cfg.dt
    if rep.interrupted:
        return None, duration, None
    if rep.aborted:
        why = rep.aborted.replace("_", " ") + (f": {rep.abort_detail}" if rep.abort_detail else "")
        return rec.summary, duration, f"trial {folder.name} aborted at t={rep.abort_t_s:.3f} s: {why} (torque zeroed)"
    return rec.summary, duration, None


class _Live(Mode):
    """Real time over CAN: the measures the system refuses printed before the first trial, the
    subject's display (unless ``display`` is off), the experimenter's live monitor for the whole
    session (its panel with ``monitor`` on a terminal, its UDP JSON stream to ``monitor_udp``)."""

    realtime = True
    with_plant = False

    def __init__(
        self, cfg: SimConfig, display: str, monitor: bool, monitor_udp: tuple[str, int] | None, quiet: bool
    ) -> None:
        self.cfg, self.display, self.monitor_panel, self.monitor_udp, self.quiet = (
            cfg,
            display,
            monitor,
            monitor_udp,
            quiet,
        )
        self.screen: Any = None

    def start(self, stop: dict[str, Any]) -> None:
        from ...io.rtlog import start_resource_tracker
        from ...timebase.live.loop import realtime_warnings
        from ...timebase.live.single import start_monitor

        warnings = realtime_warnings(self.cfg)
        console.realtime_warnings(warnings)  # before the first trial, not only in its log
        start_resource_tracker()  # before the display's and the monitor's shared memory: a hang-up cannot kill it
        if self.display != "off":
            from ...config.display import display_parts
            from ...display.loopside import LoopDisplay

            self.screen = LoopDisplay.start(
                *display_parts(self.cfg), None, None if self.display == "auto" else self.display
            )
        self._start_person(stop)
        self.monitor = start_monitor(self.monitor_panel, self.monitor_udp, warnings, self.quiet)

    def _start_person(self, stop: dict[str, Any]) -> None:
        pass

    def run_trial(self, cfg: SimConfig, p: PlannedTrial, spec: TrialSpec, folder: Path) -> Ran:
        mon = self.monitor
        watch = {} if mon is None else {"monitor": mon.shared, "trial_base": p.index}
        summary, duration_s, fault = live_trial(cfg, spec, folder, self.screen, self.with_plant, **watch)
        return Ran(summary, duration_s, fault)

    def close(self) -> None:
        if self.monitor is not None:
            self.monitor.stop()
        if self.screen is not None:
            self.screen.stop()


class PlantSubject(_Live):
    """Real time against the virtual plant process: its simulated subject brakes, and answers the road
    question as the simulated subject in simulated time does."""

    with_plant = True

    def __init__(
        self, cfg: SimConfig, seed: int, display: str, monitor: bool, monitor_udp: tuple[str, int] | None, quiet: bool
    ) -> None:
        super().__init__(cfg, display, monitor, monitor_udp, quiet)
        self.judge = SimulatedJudge(cfg, seed)

    def answer(self, p: PlannedTrial, rows: Any) -> Any:
        return self.judge.answer(p, rows)


class Person(_Live):
    """A person on the rig, who answers at the display (:class:`PersonAtDisplay`).  The practice stays
    open (one more trial each time) until the person presses Enter; the number run is then kept in
    session.json for ``--resume``."""

    def _start_person(self, stop: dict[str, Any]) -> None:
        if self.screen is None:
            raise UserError("a session with a real subject needs the display (--display off is for the plant)")
        self.person = PersonAtDisplay(self.screen, stop)

    def plan(self, proto: Protocol, seed: int, info: dict[str, Any], practised: int) -> list[PlannedTrial]:
        from ..protocol import MAX_PRACTICE_TRIALS

        n = info.get("practice_trials")
        if n is None:
            n = min(practised + 1, MAX_PRACTICE_TRIALS) if proto.practice.models else 0
        return plan(proto, seed, practice_trials=n)

    def answer(self, p: PlannedTrial, rows: Any) -> Any:
        if not p.ask_road:
            return None, None
        answered = self.person.rate(p.index + 1)
        return STOPPED if answered is None else answered
