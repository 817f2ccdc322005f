"""``bbw-sim trial --rig CONFIG``: one trial in real time, with the display, printed like a simulated one."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ... import console
from ...errors import RigError, UserError
from ...io.rtlog import HEALTH_REASONS, start_resource_tracker
from ...trial import SimConfig, TrialSpec
from ..stopping import EXIT_INTERRUPTED  # noqa: E402  (exit status after Ctrl-C / SIGTERM)
from .loop import LiveLoop, realtime_warnings
from .monitor import MonitorProcess


def start_monitor(
    panel: bool, udp: tuple[str, int] | None, warnings: tuple[str, ...], quiet: bool = False
) -> MonitorProcess | None:
    """The experimenter's live monitor for a real-time run: its panel when asked (``panel``), stdout is a
    terminal and the run is not quiet; its UDP JSON stream when ``udp`` is given; None if neither."""
    panel = panel and not quiet and sys.stdout.isatty()
    if not panel and udp is None:
        return None
    return MonitorProcess(panel=panel, udp=udp, warnings=warnings).start()


def run_trial_live(
    cfg: SimConfig,
    spec: TrialSpec,
    out: Path,
    *,
    with_plant: bool,
    quiet: bool,
    display: str = "auto",
    record_frames: Path | None = None,
    monitor: bool = True,
    monitor_udp: tuple[str, int] | None = None,
) -> int:
    out = Path(out)
    if (out / "trial.csv").exists():
        raise UserError(f"{out / 'trial.csv'} already exists; logs are never overwritten: choose another --out")
    warnings = realtime_warnings(cfg)
    console.realtime_warnings(warnings)  # before the trial arms, not only in its log
    start_resource_tracker()  # before the display's and the monitor's shared memory: a hang-up cannot kill it
    screen = mon = None
    t0 = time.perf_counter()
    try:
        if display != "off":
            from ...config.display import display_parts
            from ...display.loopside import LoopDisplay

            screen = LoopDisplay.start(*display_parts(cfg), record_frames, None if display == "auto" else display)
        mon = start_monitor(monitor, monitor_udp, warnings, quiet)
        t0 = time.perf_counter()
        rep = LiveLoop(cfg, with_plant=with_plant, display=screen, monitor=mon.shared if mon is not None else None).run(
            [spec], lambda i, s: out
        )
    finally:
        if mon is not None:
            mon.stop()
        if screen is not None:
            screen.stop()
    wall = time.perf_counter() - t0
    rec = rep.trials[-1]
    if rep.interrupted:
        console.notice(
            f"interrupted after {rep.stats.ticks_run * cfg.dt:.1f} s: torque zeroed, "
            f"disable frame sent; logs kept in {out}"
        )
        return EXIT_INTERRUPTED
    if rep.aborted:
        if rep.aborted in HEALTH_REASONS and rep.abort_detail:
            raise RigError(
                f"{rep.abort_detail}: trial aborted at t={rep.abort_t_s:.3f} s (motor off); "
                f"the rows written so far are kept in {out}"
            )
        why = rep.aborted.replace("_", " ") + (f": {rep.abort_detail}" if rep.abort_detail else "")
        raise RigError(f"trial aborted at t={rep.abort_t_s:.3f} s: {why} (torque zeroed); logs kept in {out}")
    timing = rep.stats.format().splitlines()
    console.print_outcome(
        rec.summary,
        rec.metadata,
        out,
        wall,
        rep.stats.ticks_scheduled * cfg.dt,
        quiet,
        extra=f"real time over {cfg.rig.bus.interface}; frames rejected "
        f"{rep.link.rx.counts.rejected}; {timing[0] if timing else ''}",
    )
    return 0
